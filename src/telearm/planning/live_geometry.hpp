// The live (every control cycle) clearance query's own geometry: distances with witness points
// between primitives, and sphere covers of meshes in a bounding-sphere hierarchy, all without
// allocating or locking (the control loop's rule: nothing on the control path allocates; malloc
// can take a lock and the e-stop path shares the thread). FCL allocates inside its distance
// traversal and GJK set-up, so CollisionChecker::live_distance goes through here instead
// (docs/planning.md, "The clearance guard"). Lengths in mm.
#pragma once

#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

namespace telearm::planning::live {

/// A convex primitive as a core grown by `radius`: a sphere is a point, a capsule a segment,
/// boxes and solid cylinders are their own cores (radius 0). Every pose in the base frame.
struct Core {
  enum class Kind : std::uint8_t { point, segment, box, cylinder } kind = Kind::point;
  Eigen::Vector3d a_mm = Eigen::Vector3d::Zero(), b_mm = Eigen::Vector3d::Zero();  // point: a; segment: a..b
  Eigen::Isometry3d T_base = Eigen::Isometry3d::Identity();  // box, cylinder (about its z axis, centred)
  Eigen::Vector3d half_mm = Eigen::Vector3d::Zero();         // box: half sides; cylinder: (radius, radius, half length)
  double radius_mm = 0;
};

/// The closest point of a core (not grown) to p: p itself inside a box or cylinder.
Eigen::Vector3d closest_on_core(const Core& c, const Eigen::Vector3d& p) noexcept;

struct Result {
  double distance_mm = INFINITY;  // >= 0; 0 in contact
  bool contact = false;
  Eigen::Vector3d point_a_mm = Eigen::Vector3d::Zero(), point_b_mm = Eigen::Vector3d::Zero();
};

/// The distance between two primitives with witness points on their surfaces (in contact: both
/// at one point of the overlap). Closed forms for point-anything and segment-segment; a segment
/// against a box or cylinder by golden-section minimisation of the point-core distance along it
/// (convex in the segment parameter) with a fixed count of kGoldenSteps, which brackets the
/// minimiser within 0.618^kGoldenSteps of the segment's length (< 1e-9 mm for segments under
/// 10 m). A box or cylinder against a box or cylinder by GJK on their support functions
/// (fixed-size simplex, at most 128 iterations): the distance reported is GJK's lower bound,
/// never above the true one, within 1e-10 of it relative when it converges. Always true (the
/// return value says the pair was measured).
bool core_distance(const Core& a, const Core& b, Result& out) noexcept;
inline constexpr int kGoldenSteps = 64;

/// A mesh's surface covered by equal spheres: every cell of a grid (cell_mm) whose centre is
/// within half a cell diagonal of a triangle gets a sphere of that radius at its centre. Every
/// cell a triangle passes through is one of them (a point of the triangle inside the cell is
/// within half the diagonal of its centre), and its sphere holds the whole cell, so the spheres
/// cover the surface: the distance from anything to them is never above the distance to the
/// surface. Every point of a sphere is within a diameter of the surface (its centre is within a
/// radius), so it is at most error_mm() (the diameter) below it. The spheres sit in a binary
/// bounding-sphere hierarchy in flat arrays, traversed with fixed-size stacks.
class SphereTree {
 public:
  SphereTree(std::span<const Eigen::Vector3d> vertices_mm, std::span<const std::array<int, 3>> triangles, double cell_mm);

  double sphere_radius_mm() const noexcept { return radius_mm_; }
  /// How far below the true distance to the surface a distance to the spheres may be.
  double error_mm() const noexcept { return 2 * radius_mm_; }
  int spheres() const noexcept { return static_cast<int>(centers_mm_.size()); }
  int depth() const noexcept { return depth_; }
  const std::vector<Eigen::Vector3d>& centers_mm() const noexcept { return centers_mm_; }

  /// The closest sphere (the tree posed by T_base_tree) to a primitive, if closer than
  /// `out.distance_mm` (then `out` is overwritten and true returned; point_a on the spheres).
  bool distance(const Eigen::Isometry3d& T_base_tree, const Core& c, Result& out) const noexcept;
  /// The closest pair of spheres of two trees, if closer than out.distance_mm (point_a on this).
  bool distance(const Eigen::Isometry3d& T_base_tree, const SphereTree& other, const Eigen::Isometry3d& T_base_other, Result& out) const noexcept;

  static constexpr int kMaxDepth = 48;  // the traversal stacks' size follows from it

 private:
  struct Node {
    Eigen::Vector3d center_mm;
    double radius_mm;
    int first, count;  // leaves: their spheres in centers_mm_; inner nodes: count 0
    int left, right;   // inner nodes: the children
  };
  int build(int first, int count, int depth);

  double radius_mm_ = 0;
  std::vector<Eigen::Vector3d> centers_mm_;
  std::vector<Node> nodes_;
  int depth_ = 0;
};

}  // namespace telearm::planning::live
