// CollisionModel: the arm's collision geometry as FCL objects, built once from a RobotModel and
// never changed (like RobotModel itself). Per link either the URDF <collision> shapes
// (primitives as FCL shapes; meshes read with assimp into fcl::BVHModel<OBBRSS>), or, for models
// without any collision shape (the DH thesis arms), the capsules the teleoperation engine uses
// (radius ServoLimits::link_radius_mm around each link segment, src/telearm/motion/teleop_servo.cpp).
// And the allowed-collision matrix (ACM): the link pairs never checked for self-collision.
// Lengths in mm, angles in rad. docs/planning.md describes what is modelled.
#pragma once

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/model/robot_model.hpp"

#include <Eigen/Geometry>

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

namespace fcl {
template <typename S>
class CollisionGeometry;
}
namespace telearm::planning::live {
class SphereTree;
}

namespace telearm::planning {

enum class BodyKind : std::uint8_t { box, cylinder, sphere, mesh, capsule };
const char* to_string(BodyKind k) noexcept;

/// One piece of geometry on a link.
struct CollisionBody {
  BodyKind kind = BodyKind::box;
  std::shared_ptr<const fcl::CollisionGeometry<double>> geometry;
  Eigen::Isometry3d T_link_body = Eigen::Isometry3d::Identity();  // frame/jaw links; capsules: unused
  // A sphere holding the body, in the body frame: the broad phase skips pairs whose spheres are
  // apart (and the planner's reach bound uses it).
  Eigen::Vector3d bound_center_mm = Eigen::Vector3d::Zero();
  double bound_radius_mm = 0;
  std::string source;  // the mesh file it came from, resolved ("" for primitives)
  int triangles = 0;   // meshes
  // Meshes: a vertex-clustered copy for the FCL live path (CheckerOptions::own_live_code off), and how far
  // the true surface may be from it (distances to it minus this never exceed the true ones).
  // Null for primitives (they are their own).
  std::shared_ptr<const fcl::CollisionGeometry<double>> coarse;
  double coarse_error_mm = 0;
  int coarse_triangles = 0;
  // Meshes: the spheres covering the full surface (live_geometry.hpp, a kLiveSphereCell_mm grid)
  // that the live query measures without FCL; a distance to them is never above the true one
  // and at most spheres->error_mm() below it. Null for primitives.
  std::shared_ptr<const live::SphereTree> spheres;
};

/// The grid cell of the meshes' sphere covers (live_geometry.hpp), mm: spheres of half its
/// diagonal (1.73 mm), so the live distance to a mesh is at most 3.46 mm below the true one.
inline constexpr double kLiveSphereCell_mm = 2.0;

/// How a link's pose follows from the forward kinematics.
enum class LinkPlacement : std::uint8_t {
  frame,    // T_base_link[frame] * T_frame_link (URDF links)
  jaw,      // on the gripper's jaw: T_base_link[frame] * gripper.T_frame_jaw(value) * T_frame_link
  segment,  // a capsule along the engine's link segment that starts at `frame`
            // (motion::link_segment: to frame + 1's origin, the last to the tool point)
};

struct CollisionLink {
  std::string name;  // URDF link name; capsules: the name of the joint row that moves the segment
  LinkPlacement placement = LinkPlacement::frame;
  int frame = 0;
  Eigen::Isometry3d T_frame_link = Eigen::Isometry3d::Identity();
  double capsule_radius_mm = 0, capsule_length_mm = 0;  // segment links
  std::vector<CollisionBody> bodies;
  // Moving joints between the base and this link along the chain (the jaw counts as one more):
  // links at the same depth or one apart are adjacent.
  int depth = 0;
};

/// Why a pair of links is, or is not, checked for self-collision.
enum class PairRule : std::uint8_t {
  checked,        // checked for self-collision
  same_link,      // the diagonal
  adjacent,       // at most one moving joint between them (they touch at that joint)
  never_touched,  // apart in every configuration of the sweep
  always_touched, // in contact in every configuration of the sweep (rigidly overlapping parts)
};
const char* to_string(PairRule r) noexcept;

class AllowedCollisionMatrix {
 public:
  AllowedCollisionMatrix() = default;
  explicit AllowedCollisionMatrix(int links) : n_(links), rule_(static_cast<size_t>(links * links), PairRule::checked) {}
  int size() const noexcept { return n_; }
  PairRule rule(int a, int b) const noexcept { return rule_[static_cast<size_t>(a * n_ + b)]; }
  bool allowed(int a, int b) const noexcept { return rule(a, b) != PairRule::checked; }
  void set(int a, int b, PairRule r) noexcept {
    rule_[static_cast<size_t>(a * n_ + b)] = r;
    rule_[static_cast<size_t>(b * n_ + a)] = r;
  }

 private:
  int n_ = 0;
  std::vector<PairRule> rule_;
};

struct CollisionModelOptions {
  /// Where mesh paths are resolved, as `telearm run` serves them (station_json.cpp, mesh_url):
  /// package://NAME/rest -> mesh_dir/rest; a relative path -> mesh_dir/path; absolute paths and
  /// file:// as they are. Usually the URDF's directory; empty: the model's own mesh_dir()
  /// (load_urdf_model sets it to the URDF's directory).
  std::string mesh_dir;
  double link_radius_mm = 15;  // capsules (ServoLimits::link_radius_mm's default)
  /// The ACM sweep: pairs apart (or touching) in every one of `acm_samples` uniform random
  /// configurations inside the limits (jaw included), drawn from std::mt19937_64(acm_seed).
  int acm_samples = 2000;
  std::uint64_t acm_seed = 0x5eed15;
};

class CollisionModel {
 public:
  /// Builds the geometry and the ACM. The ACM is computed once per (model, options) and cached
  /// in memory for the process, keyed on a 64-bit hash of every joint's type, transforms,
  /// offsets and limits, the tool transform, the gripper, every collision body (kind, sizes,
  /// placement, mesh vertices and triangles as loaded) and the options (link radius, samples,
  /// seed); the model's name is not part of the key. Throws std::invalid_argument naming the link
  /// and file for a mesh that cannot be read, a non-positive size or scale, or a capsule segment
  /// whose length changes with q (a prismatic joint: give the link collision shapes instead).
  static std::shared_ptr<const CollisionModel> build(const RobotModel& robot, const CollisionModelOptions& options = {});

  const RobotModel& robot() const noexcept { return robot_; }
  const CollisionModelOptions& options() const noexcept { return options_; }
  const std::vector<CollisionLink>& links() const noexcept { return links_; }
  const AllowedCollisionMatrix& acm() const noexcept { return acm_; }
  /// The link pairs (a < b) checked for self-collision: those the ACM does not allow.
  const std::vector<std::pair<int, int>>& self_pairs() const noexcept { return self_pairs_; }
  /// True when the links are the engine's capsules (the model has no collision shapes).
  bool capsules() const noexcept { return capsules_; }
  std::uint64_t key() const noexcept { return key_; }
  /// How long the ACM sweep took (0 when it came from the cache), s.
  double acm_seconds() const noexcept { return acm_seconds_; }
  int bodies() const noexcept;

  /// The pose of every body (links() order, then bodies order) for the frames in `fk`
  /// (forward_kinematics already run) and the jaw at `gripper_value` (rad or mm). `out` must
  /// hold bodies() entries.
  void body_poses(const FkWorkspace& fk, double gripper_value, std::span<Eigen::Isometry3d> out) const noexcept;

 private:
  CollisionModel(const RobotModel& robot, const CollisionModelOptions& options);
  void compute_acm();

  RobotModel robot_;
  CollisionModelOptions options_;
  std::vector<CollisionLink> links_;
  AllowedCollisionMatrix acm_;
  std::vector<std::pair<int, int>> self_pairs_;
  bool capsules_ = false;
  std::uint64_t key_ = 0;
  double acm_seconds_ = 0;
};

/// The mesh path resolved as CollisionModelOptions::mesh_dir says.
std::string resolve_mesh_path(const std::string& mesh_path, const std::string& mesh_dir);

/// A triangle mesh read with assimp (every mesh of the file, node transforms applied), in the
/// file's units. Throws std::invalid_argument naming the file and assimp's error.
struct LoadedMesh {
  std::vector<Eigen::Vector3d> vertices;
  std::vector<std::array<int, 3>> triangles;
};
LoadedMesh load_mesh(const std::string& path);

}  // namespace telearm::planning
