// Virtual fixtures on the commanded tool point (docs/thesis.md §1, §3; thesis experiment 4.2): planes and
// lines the point must stay on, a box it must stay in, spheres and boxes it must stay out of,
// and the capsule distances the engine uses to keep every link out too. Lengths in mm, base frame.
//
// Fixtures are applied incrementally, from the last commanded point toward the new target, so a
// keep-out region makes the motion slide along its surface or stop there — it never passes
// through and never jumps to the far side (a purely radial projection of the target would jump
// when the target crosses the sphere's centre).
#pragma once

#include <Eigen/Core>

#include <variant>
#include <vector>

namespace telearm::motion {

struct PlaneFixture {  // stay on the plane through `point` with unit normal `normal`
  Eigen::Vector3d point, normal;
};
struct LineFixture {  // stay on the line through `point` along unit `direction`
  Eigen::Vector3d point, direction;
};
struct KeepInBox {  // stay inside [min, max]
  Eigen::Vector3d min, max;
};
struct KeepOutSphere {
  Eigen::Vector3d center;
  double radius;
};
struct KeepOutBox {  // stay outside [min, max]
  Eigen::Vector3d min, max;
};

using Fixture = std::variant<PlaneFixture, LineFixture, KeepInBox, KeepOutSphere, KeepOutBox>;

/// Throws std::invalid_argument (naming the field) for non-finite numbers, a zero normal or
/// direction, a non-positive radius, or min > max.
void validate(const Fixture& f);

/// What the filter did to the target.
struct FixtureResult {
  Eigen::Vector3d position;  // the commanded point after all fixtures
  bool constrained = false;  // some fixture changed the target
  bool blocked = false;      // a keep-out region stopped (part of) the motion
};

/// Moves from `from` (a point that satisfies the fixtures, e.g. the last commanded one) toward
/// `target`, applying every fixture in order. Equality fixtures (plane, line) project; keep-in
/// clamps; keep-out regions slide the motion along their surface.
FixtureResult apply_fixtures(const std::vector<Fixture>& fixtures, const Eigen::Vector3d& from,
                             const Eigen::Vector3d& target);

/// Distance from point p to the segment [a, b].
double point_segment_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b) noexcept;
/// Signed clearance between a capsule (segment [a, b], radius r) and a sphere: < 0 overlaps.
double capsule_sphere_clearance(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double r, const KeepOutSphere& s) noexcept;
/// Distance from point p to a box (0 inside).
double point_box_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& min, const Eigen::Vector3d& max) noexcept;
/// Signed clearance between a capsule and a box (distance between the segment and the box,
/// by exact minimisation over the segment, minus r; < 0 overlaps).
double capsule_box_clearance(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double r, const KeepOutBox& box) noexcept;

}  // namespace telearm::motion
