// The teleoperation servo step: one control cycle from operator input to the next commanded
// joint configuration, with every safety rule in the loop and nothing that blocks or allocates
// (the Station's control thread calls it at a fixed rate; docs/kinematics.md and docs/thesis.md §1, §3).
//
//   input (joint target / joint jog / tool pose / tool twist)
//     -> virtual fixtures on the tool point (slide, never jump)
//     -> IK (IkSolver: the closed form, nearest the current command, restricted workspace, when
//        the model is of its family; else bounded numeric LM warm-started at the command)
//     -> joint limits with margins, velocity and acceleration limits
//     -> singularity scaling for tool inputs (slow down as manipulability drops, stop before
//        singular, moving away is always allowed) and keep-out checks on every link (capsules)
//     -> the clearance guard, when one is set (the station's collision layer: the arm's real
//        collision geometry against the scene and itself): slow down inside a margin while
//        approaching, refuse a step that comes closer than the stop distance
//     -> staleness: no fresh velocity input (jog, twist) for `stale_after_s` -> decelerate to a
//        stop; absolute targets (joint or tool pose) are goals and complete
//
// Joint inputs are limited in joint space (speed, acceleration, stopping distance). Tool inputs
// are limited by shrinking the task-space step until every joint can make it, so plane and line
// fixtures hold exactly along the way; their speed-up is acceleration-limited, but a stop or
// reversal the operator commands in task space may brake harder than the joint limit (the
// firmware's own rate limit still applies).
#pragma once

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/ik_solver.hpp"
#include "telearm/kinematics/jacobian.hpp"
#include "telearm/motion/fixtures.hpp"

#include <Eigen/Geometry>

#include <array>
#include <span>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

namespace telearm::motion {

/// The arm as the engine keeps it out of keep-out regions: one segment per frame i in
/// [1, fk.T_base_link.size()), from frame i's origin to frame i + 1's, the last to the tool point
/// (each a capsule of ServoLimits::link_radius_mm; a zero-length one covers nothing). The
/// planning layer's capsules for models without collision shapes are these same segments.
struct LinkSegment {
  Eigen::Vector3d a_mm, b_mm;
};
inline std::size_t link_segment_first() noexcept { return 1; }
inline std::size_t link_segment_end(const FkWorkspace& fk) noexcept { return fk.T_base_link.size(); }
inline LinkSegment link_segment(const FkWorkspace& fk, std::size_t frame) noexcept {
  const Eigen::Vector3d b = frame + 1 < fk.T_base_link.size() ? fk.T_base_link[frame + 1].translation() : fk.T_base_tool.translation();
  return {fk.T_base_link[frame].translation(), b};
}

enum class InputKind : std::uint8_t {
  none,         // nothing new: keep the last target (until stale)
  joint_target, // absolute joint configuration (rad)
  joint_jog,    // joint velocities (rad/s)
  tool_pose,    // absolute tool pose in the base frame
  tool_twist,   // tool velocity: linear mm/s, angular rad/s, in the base or the tool frame
};

struct OperatorInput {
  InputKind kind = InputKind::none;
  double t_s = 0;  // when the operator produced it (the staleness clock)
  // Velocity inputs: stop this long after this one unless another comes (0 = the limits'
  // stale_after_s; at most kMaxStaleAfterS): a remote client's window follows its jitter.
  double stale_after_s = 0;
  std::array<double, kMaxDof> joints{};  // joint_target (rad) or joint_jog (rad/s)
  Eigen::Isometry3d T_base_tool = Eigen::Isometry3d::Identity();
  Eigen::Vector3d linear_mm_s = Eigen::Vector3d::Zero(), angular_rad_s = Eigen::Vector3d::Zero();
  bool twist_in_tool_frame = false;
  // Tool inputs: refuse (hold, status unreachable) a target whose point is out of reach,
  // instead of moving to the nearest reachable pose (the restricted workspace). A reachable
  // point with an orientation the arm cannot take (5 DOF) still goes to the nearest one.
  bool refuse_out_of_reach = false;
};

/// The longest a velocity input may keep the arm moving without a newer one, whoever asks.
inline constexpr double kMaxStaleAfterS = 0.3;

struct ServoLimits {
  double joint_margin_rad = 2.0 * M_PI / 180;  // stay this far inside the model's limits
  std::array<double, kMaxDof> max_velocity_rad_s{};     // 0 -> the model's, else 1 rad/s
  std::array<double, kMaxDof> max_acceleration_rad_s2{};  // 0 -> 4 rad/s^2
  double stale_after_s = 0.1;
  // Manipulability of J with its position rows divided by `characteristic_length_mm`:
  // full speed above slow_below, zero at stop_below (unless the step raises it).
  double characteristic_length_mm = 400;
  double slow_below = 0.02, stop_below = 0.002;  // below ~5 % of the slow zone counts as stopped
  double link_radius_mm = 15;  // capsule radius of every link for keep-out checks
  // The clearance guard (set_guard): inside clearance_slow_mm the speed at which the clearance
  // may fall is limited, linearly from clearance_approach_mm_s at the margin down to
  // clearance_min_approach_mm_s at the stop distance (so the arm still arrives there instead of
  // creeping); a step that would end closer than clearance_stop_mm is refused. Motion along the
  // obstacle (the clearance not falling) and away from it keeps its speed. The tool point keeps
  // out of keep-out spheres and boxes grown by link_radius_mm + clearance_stop_mm, so it slides
  // along them just outside the stop distance.
  double clearance_slow_mm = 40, clearance_stop_mm = 2;
  double clearance_approach_mm_s = 200, clearance_min_approach_mm_s = 10;
  // Numeric IK (models outside the closed-form family), per solve in the control loop. A
  // 100 Hz loop has 10 ms per cycle; a tool pose gets the warm start from the command plus a
  // few seeded restarts, a tool twist step (small, always near the command) the warm start
  // only. What is not solved within this is unreachable for that cycle (the servo holds).
  double numeric_ik_budget_us = 1000;
  int numeric_ik_pose_attempts = 4;       // warm start + 3 restarts
  double numeric_ik_cycle_budget_us = 2000;  // all IK solves of one tool-twist cycle together
};

enum class StepStatus : std::uint8_t {
  moving, holding, stale_stopping, blocked_by_fixture, singularity_slowed, singularity_stopped, limit_reached, unreachable,
  clearance_slowed, blocked_by_collision,
};

/// What the servo asks the collision layer: the arm's clearance at q (mm: the closest distance
/// between its collision geometry and the scene or itself; <= 0 in contact; +infinity when there
/// is nothing to measure). Called from the servo's step (the control thread): must not block or
/// allocate.
class ClearanceGuard {
 public:
  virtual ~ClearanceGuard() = default;
  virtual double clearance_mm(std::span<const double> q) noexcept = 0;
};
const char* to_string(StepStatus s) noexcept;

struct StepResult {
  StepStatus status = StepStatus::holding;
  Reachability reachability = Reachability::exact;  // of the operator's target, for tool inputs
  double position_residual_mm = 0, orientation_residual_rad = 0;  // target vs nearest reachable
  double speed_scale = 1;                           // singularity scaling applied (0..1)
  double manipulability = 0;
  double clearance_scale = 1;                       // the clearance guard's scaling (0..1)
};

class TeleopServo {
 public:
  /// Any serial chain of up to kMaxDof joints: the closed-form IK when the model is of its family,
  /// else the numeric one (IkSolver; position + approach axis for 5 joints, position only below
  /// 5), solving inside the limits with margins. Throws std::invalid_argument when q0 is outside
  /// the limits or the numeric solver cannot take the model.
  TeleopServo(const RobotModel& model, const ServoLimits& limits, const Eigen::VectorXd& q0);

  void set_fixtures(std::vector<Fixture> fixtures);  // validated; allocates (only on a scene edit)
  /// The clearance guard (not owned; nullptr: none), e.g. after a scene edit. `slowing` false
  /// keeps the stop but not the slowing (a checked path is followed at its own timing: slowing
  /// it would let the target run ahead and the arm cut its corners).
  void set_guard(ClearanceGuard* guard, bool slowing = true) noexcept;
  void set_guard_slowing(bool slowing) noexcept { guard_slowing_ = slowing; }
  /// Jumps the commanded state to q (at rest, no held input) — for following the measured arm
  /// while it is not armed, so arming never starts with a jump. q is clamped into the limits.
  void reset(std::span<const double> q) noexcept;
  /// The joint range the servo keeps to (limits with margins), rad.
  double lower(int joint) const noexcept { return lo_[static_cast<size_t>(joint)]; }
  double upper(int joint) const noexcept { return hi_[static_cast<size_t>(joint)]; }
  double max_velocity(int joint) const noexcept { return vmax_[static_cast<size_t>(joint)]; }  // rad/s or mm/s
  /// One control cycle of length dt_s at time now_s. Never allocates.
  StepResult step(const OperatorInput& input, double dt_s, double now_s) noexcept;

  std::span<const double> q_commanded() const noexcept { return {q_.data(), static_cast<size_t>(dof_)}; }
  std::span<const double> qd_commanded() const noexcept { return {qd_.data(), static_cast<size_t>(dof_)}; }
  const Eigen::Isometry3d& T_base_tool_commanded() const noexcept { return fk_.T_base_tool; }
  const FkWorkspace& frames() const noexcept { return fk_; }
  IkMethod ik_method() const noexcept { return ik_pose_->method(); }
  /// The IK in use, one line (for logs).
  std::string ik_description() const { return ik_pose_->description(); }

 private:
  double clearance(const FkWorkspace& fk) const noexcept;  // min link/tool clearance to keep-outs
  double manipulability_of(const FkWorkspace& fk) noexcept;
  double singularity_scale(double w_now, double w_next) const noexcept;

  const RobotModel& model_;
  ServoLimits limits_;
  int dof_;
  std::vector<Fixture> fixtures_;
  std::vector<Fixture> tool_fixtures_;
  bool has_equality_fixtures_ = false;  // a plane or line: tool poses then move in task space  // keep-outs grown by the link radius, for the tool point
  std::array<double, kMaxDof> q_{}, qd_{}, lo_{}, hi_{}, vmax_{}, amax_{};
  double last_input_t_ = -1e300;
  double w_current_ = -1;  // manipulability of fk_ (negative: not computed yet)
  double clearance_current_ = NAN;  // keep-out clearance of fk_ (NaN: not computed yet)
  ClearanceGuard* guard_ = nullptr;
  bool guard_slowing_ = true;
  double guard_current_ = NAN;  // the guard's clearance at q_ (NaN: not asked yet)
  OperatorInput held_;  // the last input (velocity inputs repeat until stale)
  FkWorkspace fk_, fk_trial_;
  Jacobian J_;
  IkResult ik_result_;
  // The numeric solvers work on this copy with the servo's limits (margins included), so a
  // solution is never clamped off the target afterwards. Both solvers keep a reference to it.
  std::optional<RobotModel> ik_model_;
  std::optional<IkSolver> ik_pose_;   // tool poses (closed form or warm start + few restarts)
  std::optional<IkSolver> ik_local_;  // tool-twist steps (closed form or warm start only)
  // Five numeric joints: position + approach is often not reachable (an SO-101-class arm has
  // its approach in the arm's vertical plane), so a missed target falls back to the tool point
  // alone, nearest the command — the closed form's "nearest orientation" (orientation_adjusted).
  std::optional<IkSolver> ik_pose_point_, ik_local_point_;
  void solve_tool(IkSolver& ik, std::optional<IkSolver>& point_ik, const Eigen::Isometry3d& T) noexcept;
  /// The last solve was of the operator's target: report its reachability and residuals, and
  /// drop it (nearest = -1) when the input refuses out-of-reach targets.
  void take_target_reach(StepResult& r) noexcept;
};

}  // namespace telearm::motion
