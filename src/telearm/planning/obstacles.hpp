// Planning-side scene obstacles: what the collision checker and the planner avoid. Independent
// of the station's Scene (src/telearm/station/scene.hpp), which converts its keep-out items into
// these. Lengths in mm, every pose in the arm's base frame.
#pragma once

#include <Eigen/Geometry>

#include <array>
#include <string>
#include <variant>
#include <vector>

namespace telearm::planning {

struct SphereObstacle {
  Eigen::Vector3d center_mm = Eigen::Vector3d::Zero();
  double radius_mm = 0;
};
/// A box of full edge lengths `size_mm`, centred on T_base_box's origin along its axes.
struct BoxObstacle {
  Eigen::Isometry3d T_base_box = Eigen::Isometry3d::Identity();
  Eigen::Vector3d size_mm = Eigen::Vector3d::Zero();
};
/// A solid cylinder about T_base_cylinder's z axis, centred on its origin (URDF's convention).
struct CylinderObstacle {
  Eigen::Isometry3d T_base_cylinder = Eigen::Isometry3d::Identity();
  double radius_mm = 0, length_mm = 0;
};
/// A triangle mesh, vertices in the base frame (mm), triangles as vertex indices. FCL treats
/// it as a surface: an arm part wholly inside a closed mesh does not touch it.
struct MeshObstacle {
  std::vector<Eigen::Vector3d> vertices_mm;
  std::vector<std::array<int, 3>> triangles;
};

using ObstacleShape = std::variant<SphereObstacle, BoxObstacle, CylinderObstacle, MeshObstacle>;

struct Obstacle {
  std::string name;  // shown in contacts ("obstacle 'table'"); may be empty
  ObstacleShape shape;
};

/// The axis-aligned box [min_mm, max_mm] (the station's keep-out box).
BoxObstacle box_between(const Eigen::Vector3d& min_mm, const Eigen::Vector3d& max_mm);
/// The 12 triangles of a box's surface (a mesh stand-in for `box`, e.g. for tests).
MeshObstacle box_as_mesh(const BoxObstacle& box);

/// "sphere", "box", "cylinder", "mesh".
const char* kind_name(const ObstacleShape& s) noexcept;
/// How an obstacle is named in contacts: "obstacle 'table'" or "obstacle #2 (box)".
std::string obstacle_label(const Obstacle& o, size_t index);

/// Throws std::invalid_argument naming the obstacle and field, with what was expected and what
/// came: non-finite numbers, non-positive sizes, a non-rigid pose, a mesh with no triangles or
/// an index outside its vertices.
void validate(const Obstacle& o, size_t index);

}  // namespace telearm::planning
