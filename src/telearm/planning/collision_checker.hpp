// CollisionChecker: is a configuration free (joint limits, self-collision outside the ACM, the
// scene obstacles), and how far is the arm from contact. Built on FCL; capsule links against
// spheres use our own capsule clearance code (motion/fixtures.hpp), which is faster there
// (bench/bench_planning.cpp: ~10 % more checks/s among 8 spheres), and checked against FCL in
// tests/unit/planning. Against boxes our capsule_box_clearance (exact minimisation along the
// segment) is slower than FCL's GJK (~25 % fewer checks/s), so boxes go through FCL. The live
// (every control cycle) query goes through our own allocation-free geometry instead
// (live_geometry.hpp), not FCL. Const after construction; every query writes into a caller-owned
// CheckerWorkspace (one per thread). Lengths in mm, angles in rad.
#pragma once

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/planning/collision_model.hpp"
#include "telearm/planning/live_geometry.hpp"
#include "telearm/planning/obstacles.hpp"

#include <Eigen/Geometry>

#include <cmath>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace telearm::planning {

struct CheckerOptions {
  /// Every arm body is grown by this much in is_valid (not in distance): a valid state then
  /// keeps >= padding_mm from every obstacle and >= 2 padding_mm between checked link pairs,
  /// except between two mesh bodies (checked for contact only: a BVH-to-BVH distance is too slow
  /// for the planner's inner loop). Primitives grow along their faces (a superset of the rounded
  /// offset), so the clearance is at least the padding, sometimes more.
  /// The planner sets it so that its discrete motion checks are sound (docs/planning.md).
  double padding_mm = 0;
  /// The gripper jaw's joint value (rad or mm) for models with a gripper; unset: its minimum.
  std::optional<double> gripper_value;
  /// Capsule links against spheres through motion/fixtures.hpp instead of FCL (the same answer,
  /// faster). Off: everything through FCL (the bench's peer).
  bool own_capsule_code = true;
  /// live_distance through our own allocation-free geometry (live_geometry.hpp: primitive
  /// distances, meshes as sphere covers). Off: the FCL path on the coarse meshes it replaced
  /// (allocates inside FCL; kept as the bench's peer).
  bool own_live_code = true;
};

/// What touches or is closest: link `link_a` and either link `link_b` (self) or obstacle
/// `obstacle` (scene), -1 for the unused one.
struct PairId {
  int link_a = -1, link_b = -1, obstacle = -1;
  bool self() const noexcept { return link_b >= 0; }
  bool valid() const noexcept { return link_a >= 0; }
};

/// Why is_valid said no.
struct Invalidity {
  enum class Kind : std::uint8_t { none, bad_input, joint_limit, self_collision, scene_collision } kind = Kind::none;
  PairId pair;
  int joint = -1;  // joint_limit: the actuated joint
};

/// The closest pair (arm vs scene and the checked self pairs), witness points in the base frame.
struct Clearance {
  double distance_mm = INFINITY;  // >= 0; 0 in contact; infinity when nothing is there to measure
  bool contact = false;
  PairId pair;
  Eigen::Vector3d point_a_mm = Eigen::Vector3d::Zero();  // on link_a
  Eigen::Vector3d point_b_mm = Eigen::Vector3d::Zero();  // on link_b or the obstacle
};

class CollisionChecker;

/// Scratch for one thread's queries; construct once per checker (allocates), reuse.
struct CheckerWorkspace {
  explicit CheckerWorkspace(const CollisionChecker& checker);
  FkWorkspace fk;
  std::vector<Eigen::Isometry3d> T_base_body;  // CollisionModel::body_poses order
  std::vector<Eigen::Vector3d> bound_center_mm;
  std::vector<Eigen::Vector3d> segment_a_mm, segment_b_mm;  // capsule bodies: the segment ends
  long long checks = 0;  // is_valid calls so far (statistics)
};

class CollisionChecker {
 public:
  /// Validates every obstacle (validate(), obstacles.hpp) and builds its FCL geometry.
  /// Throws std::invalid_argument naming the bad obstacle or option.
  CollisionChecker(std::shared_ptr<const CollisionModel> model, std::vector<Obstacle> scene, CheckerOptions options = {});

  const CollisionModel& model() const noexcept { return *model_; }
  const std::shared_ptr<const CollisionModel>& model_ptr() const noexcept { return model_; }
  const std::vector<Obstacle>& scene() const noexcept { return scene_; }
  const CheckerOptions& options() const noexcept { return options_; }
  double gripper_value() const noexcept { return gripper_value_; }
  int dof() const noexcept { return model_->robot().dof(); }

  /// q (dof values) inside the joint limits, no checked self pair and no arm body vs obstacle in
  /// contact (with the padding). `why`, when given, says what failed first.
  bool is_valid(std::span<const double> q, CheckerWorkspace& ws, Invalidity* why = nullptr) const noexcept;
  /// The closest distance (no padding) over the checked self pairs and arm vs every obstacle.
  Clearance distance(std::span<const double> q, CheckerWorkspace& ws) const noexcept;
  /// The same for every control cycle (the station's clearance guard), without allocating or
  /// locking (own_live_code): primitives by our closed forms (live_geometry.hpp), exact; meshes
  /// by the spheres covering them (CollisionBody::spheres), never above the true distance and at
  /// most live_error_mm() below it (contact: possibly touching). Links no joint moves (the base)
  /// are left out: their distance never changes. `jaw`: the gripper jaw's joint value (rad or mm,
  /// clamped to its limits) for this query; unset or not finite: gripper_value().
  Clearance live_distance(std::span<const double> q, CheckerWorkspace& ws, std::optional<double> jaw = std::nullopt) const noexcept;
  /// How far below the true distance live_distance may be: the largest sum of the two sides'
  /// sphere diameters over the pairs it measures (0 with no mesh anywhere); with own_live_code
  /// off, the coarse meshes' bound instead.
  double live_error_mm() const noexcept { return live_error_mm_; }
  /// The jaw value a live query with `jaw` uses.
  double jaw_value(std::optional<double> jaw) const noexcept;

  /// "link 'upper_arm'" / "obstacle 'table'" / "obstacle #0 (sphere)".
  std::string link_label(int link) const;
  /// "link 'a' and link 'b'", "link 'a' and obstacle 'x'".
  std::string describe(const PairId& pair) const;
  /// One sentence: "self-collision: link 'a' and link 'b'", "joint 2 (elbow) at 3.2 rad is
  /// outside its limits [-3.14, 3.14]", ...
  std::string describe(const Invalidity& why, std::span<const double> q) const;

  /// Poses every body for q (FK, capsule ends, bounding spheres) into ws.
  void place(std::span<const double> q, CheckerWorkspace& ws) const noexcept { place(q, ws, gripper_value_); }
  void place(std::span<const double> q, CheckerWorkspace& ws, double jaw) const noexcept;

 private:
  Clearance distance(std::span<const double> q, CheckerWorkspace& ws, bool live, double jaw) const noexcept;
  Clearance own_live_distance(std::span<const double> q, CheckerWorkspace& ws, double jaw) const noexcept;
  live::Core body_core(int body, const CheckerWorkspace& ws) const noexcept;
  bool body_hits_obstacle(int body, int obstacle, const CheckerWorkspace& ws) const noexcept;
  bool bodies_hit(int a, int b, const CheckerWorkspace& ws) const noexcept;

  std::shared_ptr<const CollisionModel> model_;
  std::vector<Obstacle> scene_;
  CheckerOptions options_;
  double gripper_value_ = 0;
  struct Body {
    int link = 0;
    BodyKind kind = BodyKind::box;
    // padded, padded2: grown by padding and by twice it (null for meshes, which cannot grow)
    std::shared_ptr<const fcl::CollisionGeometry<double>> exact, padded, padded2;
    std::shared_ptr<const fcl::CollisionGeometry<double>> coarse;  // meshes: for live_distance
    std::shared_ptr<const fcl::CollisionGeometry<double>> against_mesh;  // spheres: an equal ellipsoid for distances to meshes
    double coarse_error_mm = 0;
    double bound_radius_mm = 0;
    double capsule_radius_mm = 0;
    std::shared_ptr<const live::SphereTree> spheres;  // meshes: for live_distance
    Eigen::Vector3d half_mm = Eigen::Vector3d::Zero();  // box: half sides; cylinder: (r, r, half length)
    double radius_mm = 0;                                // sphere
  };
  std::vector<Body> bodies_;
  double live_error_mm_ = 0;
  std::vector<std::vector<int>> link_bodies_;
  struct Scene {
    std::shared_ptr<const fcl::CollisionGeometry<double>> geometry, padded;  // padded: for mesh links
    std::shared_ptr<const fcl::CollisionGeometry<double>> against_mesh;      // spheres: an equal ellipsoid for distances to meshes
    Eigen::Isometry3d T_base = Eigen::Isometry3d::Identity();
    Eigen::Vector3d bound_center_mm = Eigen::Vector3d::Zero();
    double bound_radius_mm = 0;
    bool own_sphere = false;  // capsule links against it through motion::capsule_sphere_clearance
    live::Core core;          // primitives, for live_distance
    std::shared_ptr<const live::SphereTree> spheres;  // meshes: for live_distance
  };
  std::vector<Scene> objects_;
};

}  // namespace telearm::planning
