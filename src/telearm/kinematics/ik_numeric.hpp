// Numeric inverse kinematics for any serial chain (tested on 4-7 joints): Levenberg-Marquardt
// on weighted position and orientation errors inside the joint limits, with random restarts
// until a solution is found (or max_solutions distinct ones), a time budget or an attempt cap
// stops it. The first attempt starts at the seed; restarts draw from a generator seeded per
// solve, so the result depends only on (model, options, target, seed) unless the time budget
// cuts the search short (tests set time_budget_us = 0 and rely on max_attempts).
//
// Writes the same IkResult as the closed form: solutions in slots 0..branch_count-1, nearest
// to the seed in `nearest`. Never allocates after the workspace is built.
#pragma once

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/ik_analytic.hpp"
#include "telearm/model/robot_model.hpp"

#include <Eigen/Geometry>

#include <cstdint>
#include <optional>
#include <span>
#include <string_view>

namespace telearm {

/// What part of the target pose the solver must reach.
enum class IkMode : std::uint8_t {
  full_pose,          // position and orientation (6 constraints)
  position_only,      // tool point only (3)
  position_approach,  // tool point and the approach axis direction, free roll about it (5)
};
const char* to_string(IkMode m) noexcept;
std::optional<IkMode> ik_mode_from_string(std::string_view s) noexcept;

struct NumericIkOptions {
  IkMode mode = IkMode::full_pose;
  double position_tolerance_mm = 1e-4;      // converged when |p - p_target| <= this ...
  double orientation_tolerance_rad = 1e-6;  // ... and the constrained rotation error <= this
  // Position errors are divided by this length before they meet orientation errors (rad), so
  // 1 rad counts as much as length_scale_mm. 0: the chain's reach (sum of its link offsets).
  double length_scale_mm = 0;
  double orientation_weight = 1.0;          // extra weight on the orientation rows
  double time_budget_us = 5000;             // wall-clock budget per solve; <= 0: no time limit
  int max_attempts = 2000;                  // the seed, then random restarts (caps the search)
  int max_iterations = 60;                  // LM iterations per attempt
  int max_solutions = 1;                    // distinct solutions to collect (1..kMaxIkBranches)
  std::uint64_t rng_seed = 0x7e1ea4;        // restart generator, reseeded every solve
  Eigen::Vector3d approach_axis_tool = Eigen::Vector3d::UnitZ();  // position_approach: tool axis
};

/// How the last solve went (for benchmarks, logs and the CLI).
struct NumericIkStats {
  int attempts = 0;
  int iterations = 0;
  bool budget_exhausted = false;  // stopped by time_budget_us, not by success or max_attempts
  double elapsed_us = 0;
};

/// Caller-owned scratch for one model (allocates once, here).
struct NumericIkWorkspace {
  explicit NumericIkWorkspace(const RobotModel& model) : fk(model) {}
  FkWorkspace fk;
};

class NumericIk {
 public:
  /// Throws std::invalid_argument when the model has more than kMaxDof joints or the options
  /// are out of range (each message names the option).
  explicit NumericIk(const RobotModel& model, NumericIkOptions options = {});

  /// seed: dof joint values (rad / mm). Reachability is exact when at least one solution met
  /// the tolerances, else unreachable with the best attempt in slot 0 (status unreachable).
  /// orientation_residual_rad measures what the mode constrains (0 for position_only; the
  /// angle between approach axes for position_approach).
  void solve(const Eigen::Isometry3d& T_base_tool_target, std::span<const double> seed, NumericIkWorkspace& ws,
             IkResult& out, NumericIkStats* stats = nullptr) const noexcept;

  const NumericIkOptions& options() const noexcept { return options_; }
  const RobotModel& model() const noexcept { return *model_; }

 private:
  const RobotModel* model_;
  NumericIkOptions options_;
  double length_scale_mm_ = 1;
};

}  // namespace telearm
