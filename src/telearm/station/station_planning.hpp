// Internal to the Station (station.cpp, station_commands.cpp, station_planning.cpp): the bridge to
// the planning library (src/telearm/planning) — the scene's keep-out items as obstacles, and the
// clearance guard the control loop gives the servo (the arm's collision geometry against the
// scene and itself, every cycle). Not part of any API. docs/planning.md "In the station".
#pragma once

#include "telearm/motion/teleop_servo.hpp"
#include "telearm/planning/collision_checker.hpp"
#include "telearm/station/scene.hpp"

#include <array>
#include <optional>
#include <memory>
#include <span>
#include <vector>

namespace telearm::station::detail {

/// The scene's keep-out spheres, boxes, cylinders and meshes as obstacles, named by their item
/// ids (keep-in boxes, planes, lines and graspable objects are not obstacles).
std::vector<planning::Obstacle> scene_obstacles(const Scene& scene);

/// The servo's clearance guard: CollisionChecker::distance for one thread (the control thread),
/// with the closest pair of the last configuration asked kept for the state.
class CollisionGuard final : public motion::ClearanceGuard {
 public:
  explicit CollisionGuard(std::shared_ptr<const planning::CollisionChecker> checker);
  double clearance_mm(std::span<const double> q) noexcept override;
  /// The jaw's joint value (rad or mm) the queries place the gripper at; unset: the checker's
  /// gripper_value(). The station sets the commanded jaw every cycle before the servo's step, so
  /// an open jaw is measured open (a change drops the cached answer).
  void set_jaw(std::optional<double> jaw_value) noexcept;
  const std::optional<double>& jaw() const noexcept { return jaw_; }
  /// The closest pair at q (computed again unless q is the configuration asked last).
  const planning::Clearance& clearance_at(std::span<const double> q) noexcept;
  const planning::CollisionChecker& checker() const noexcept { return *checker_; }
  /// "link 'x' and obstacle 'y'" into `out` (NUL-terminated, cut to fit; empty for no pair),
  /// without allocating (the control loop writes it into the snapshot).
  void describe(const planning::PairId& pair, std::array<char, 160>& out) const noexcept;

 private:
  std::shared_ptr<const planning::CollisionChecker> checker_;
  planning::CheckerWorkspace ws_;
  std::array<double, kMaxDof> last_q_{};
  bool has_last_ = false;
  std::optional<double> jaw_;
  planning::Clearance last_;
};

}  // namespace telearm::station::detail
