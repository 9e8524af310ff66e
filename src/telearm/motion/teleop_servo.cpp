// The teleoperation servo step (see teleop_servo.hpp).
#include "telearm/motion/teleop_servo.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

namespace telearm::motion {

const char* to_string(StepStatus s) noexcept {
  switch (s) {
    case StepStatus::moving: return "moving";
    case StepStatus::holding: return "holding";
    case StepStatus::stale_stopping: return "stale_stopping";
    case StepStatus::blocked_by_fixture: return "blocked_by_fixture";
    case StepStatus::singularity_slowed: return "singularity_slowed";
    case StepStatus::singularity_stopped: return "singularity_stopped";
    case StepStatus::limit_reached: return "limit_reached";
    case StepStatus::unreachable: return "unreachable";
    case StepStatus::clearance_slowed: return "clearance_slowed";
    case StepStatus::blocked_by_collision: return "blocked_by_collision";
  }
  return "holding";
}

TeleopServo::TeleopServo(const RobotModel& model, const ServoLimits& limits, const Eigen::VectorXd& q0)
    : model_(model), limits_(limits), dof_(model.dof()), fk_(model), fk_trial_(model), J_(6, model.dof()) {
  if (q0.size() != dof_) throw std::invalid_argument(fmt::format("teleop servo: expected {} initial joint values, got {}", dof_, q0.size()));
  for (int i = 0; i < dof_; ++i) {
    const Joint& j = model.actuated_joint(i);
    const size_t u = static_cast<size_t>(i);
    lo_[u] = j.min + limits.joint_margin_rad;
    hi_[u] = j.max - limits.joint_margin_rad;
    if (lo_[u] > hi_[u]) lo_[u] = hi_[u] = 0.5 * (j.min + j.max);
    if (!(q0[i] >= lo_[u] && q0[i] <= hi_[u]))
      throw std::invalid_argument(fmt::format("teleop servo: initial {} = {} rad is outside [{}, {}] (limits with margin)", j.name, q0[i], lo_[u], hi_[u]));
    q_[u] = q0[i];
    vmax_[u] = limits.max_velocity_rad_s[u] > 0 ? limits.max_velocity_rad_s[u] : (j.max_velocity > 0 ? j.max_velocity : 1.0);
    amax_[u] = limits.max_acceleration_rad_s2[u] > 0 ? limits.max_acceleration_rad_s2[u] : 4.0;
  }
  forward_kinematics(model_, q_commanded(), fk_);
  if (spherical_wrist_arm_of(model)) {
    // The closed form, exactly as before the facade: its own limit and workspace rules.
    ik_pose_.emplace(model);
    ik_local_.emplace(model);
  } else {
    Eigen::VectorXd lo(dof_), hi(dof_);
    for (int i = 0; i < dof_; ++i) {
      lo[i] = lo_[static_cast<size_t>(i)];
      hi[i] = hi_[static_cast<size_t>(i)];
    }
    ik_model_.emplace(model.with_narrowed_limits(lo, hi));
    IkSolverOptions o;
    o.allow_closed_form = false;
    // Teleoperation accuracy, not the solver's 1e-4 mm default: fewer iterations per cycle.
    o.numeric.position_tolerance_mm = 1e-3;
    o.numeric.orientation_tolerance_rad = 1e-5;
    o.numeric.time_budget_us = limits.numeric_ik_budget_us;
    o.numeric.max_attempts = std::max(1, limits.numeric_ik_pose_attempts);
    o.numeric.max_iterations = 60;
    o.numeric.max_solutions = 1;
    ik_pose_.emplace(*ik_model_, o);
    o.numeric.max_attempts = 1;  // a twist step is a small move from the command: no restarts
    o.numeric.max_iterations = 30;
    ik_local_.emplace(*ik_model_, o);
    if (ik_local_->mode() == IkMode::position_approach) {
      o.mode = IkMode::position_only;
      ik_local_point_.emplace(*ik_model_, o);
      o.numeric.max_attempts = std::max(1, limits.numeric_ik_pose_attempts);
      o.numeric.max_iterations = 60;
      ik_pose_point_.emplace(*ik_model_, o);
    }
  }
}

void TeleopServo::solve_tool(IkSolver& ik, std::optional<IkSolver>& point_ik, const Eigen::Isometry3d& T) noexcept {
  ik.solve(T, q_commanded(), ik_result_);
  if (ik_result_.nearest >= 0 || !point_ik) return;
  point_ik->solve(T, q_commanded(), ik_result_);
  if (ik_result_.nearest < 0) return;
  ik_result_.reachability = Reachability::orientation_adjusted;
  ik_result_.orientation_residual_rad = Eigen::AngleAxisd(T.linear().transpose() * ik_result_.T_base_tool_solved.linear()).angle();
}

void TeleopServo::reset(std::span<const double> q) noexcept {
  const size_t n = std::min(q.size(), static_cast<size_t>(dof_));
  for (size_t i = 0; i < n; ++i) {
    q_[i] = std::isfinite(q[i]) ? std::clamp(q[i], lo_[i], hi_[i]) : q_[i];
    qd_[i] = 0;
  }
  held_ = OperatorInput{};
  last_input_t_ = -1e300;
  forward_kinematics(model_, q_commanded(), fk_);
  w_current_ = -1;
  clearance_current_ = NAN;
  guard_current_ = NAN;
}

void TeleopServo::set_guard(ClearanceGuard* guard, bool slowing) noexcept {
  guard_ = guard;
  guard_slowing_ = slowing;
  guard_current_ = NAN;
}

void TeleopServo::set_fixtures(std::vector<Fixture> fixtures) {
  for (const Fixture& f : fixtures) validate(f);
  fixtures_ = std::move(fixtures);
  clearance_current_ = NAN;
  // The tool point is the end of a capsule: keep it a link radius further out.
  tool_fixtures_ = fixtures_;
  has_equality_fixtures_ = false;
  for (const Fixture& f : fixtures_)
    has_equality_fixtures_ |= std::holds_alternative<PlaneFixture>(f) || std::holds_alternative<LineFixture>(f);
  const double r = limits_.link_radius_mm + limits_.clearance_stop_mm;
  for (Fixture& f : tool_fixtures_) {
    if (auto* s = std::get_if<KeepOutSphere>(&f)) s->radius += r;
    else if (auto* b = std::get_if<KeepOutBox>(&f)) {
      b->min.array() -= r;
      b->max.array() += r;
    }
  }
}

double TeleopServo::singularity_scale(double w_now, double w_next) const noexcept {
  if (!(w_next < w_now) || w_now >= limits_.slow_below) return 1.0;  // moving away, or far from it
  const double s = (w_now - limits_.stop_below) / (limits_.slow_below - limits_.stop_below);
  return s < 0.05 ? 0.0 : std::min(s, 1.0);
}

void TeleopServo::take_target_reach(StepResult& r) noexcept {
  r.reachability = ik_result_.reachability;
  r.position_residual_mm = ik_result_.position_residual_mm;
  r.orientation_residual_rad = ik_result_.orientation_residual_rad;
  if (held_.refuse_out_of_reach &&
      (ik_result_.reachability == Reachability::position_clamped || ik_result_.reachability == Reachability::unreachable))
    ik_result_.nearest = -1;  // inverse mode: an out-of-reach target is refused, not approached
}

double TeleopServo::manipulability_of(const FkWorkspace& fk) noexcept {
  geometric_jacobian(model_, fk, J_);
  J_.topRows<3>() /= limits_.characteristic_length_mm;  // dimensionless
  // Fixed maximum sizes: no heap in the loop.
  using Small = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxDof, kMaxDof>;
  if (dof_ >= 6) {
    const Eigen::Matrix<double, 6, 6> JJt = J_ * J_.transpose();
    return std::sqrt(std::max(0.0, JJt.determinant()));
  }
  if (dof_ == 5) {  // the thesis arm: a fixed-size product and determinant
    const Eigen::Matrix<double, 6, 5> J5 = J_.leftCols<5>();
    const Eigen::Matrix<double, 5, 5> JtJ = J5.transpose() * J5;
    return std::sqrt(std::max(0.0, JtJ.determinant()));
  }
  const Small JtJ = J_.transpose() * J_;
  return std::sqrt(std::max(0.0, JtJ.determinant()));
}

double TeleopServo::clearance(const FkWorkspace& fk) const noexcept {
  double best = INFINITY;
  for (std::size_t i = link_segment_first(); i < link_segment_end(fk); ++i) {
    const auto [a, b] = link_segment(fk, i);
    if ((b - a).norm() < 1e-9) continue;
    for (const Fixture& f : fixtures_) {
      if (const auto* s = std::get_if<KeepOutSphere>(&f)) best = std::min(best, capsule_sphere_clearance(a, b, limits_.link_radius_mm, *s));
      else if (const auto* bx = std::get_if<KeepOutBox>(&f)) best = std::min(best, capsule_box_clearance(a, b, limits_.link_radius_mm, *bx));
    }
  }
  return best;
}

StepResult TeleopServo::step(const OperatorInput& input, double dt, double now_s) noexcept {
  StepResult r;
  if (!(dt > 0)) return r;
  if (input.kind != InputKind::none) {
    held_ = input;
    last_input_t_ = input.t_s;
  }
  // Only velocity inputs go stale: a jog or twist means "keep moving while I keep saying so",
  // so silence must stop it. An absolute target (joint or tool pose) is a goal the motion
  // completes under the limits; stopping it is an explicit command (stop, lease loss).
  const bool velocity_input = held_.kind == InputKind::joint_jog || held_.kind == InputKind::tool_twist;
  const double stale_after_s = held_.stale_after_s > 0 ? std::min(held_.stale_after_s, kMaxStaleAfterS) : limits_.stale_after_s;
  const bool stale = velocity_input && now_s - last_input_t_ > stale_after_s;
  const size_t n = static_cast<size_t>(dof_);
  // w of the current command: last step's result (a Jacobian and a determinant saved per cycle).
  const double w_now = w_current_ >= 0 ? w_current_ : manipulability_of(fk_);
  std::array<double, kMaxDof> q_checked{};  // the configuration whose w was computed in the singular check
  double w_checked = -1;
  std::array<double, kMaxDof> v{};  // this cycle's joint velocity

  // Joint-space motion toward `goal` (targets) or at the jog velocity `goal` (jogs).
  auto joint_motion = [&](bool is_target, const std::array<double, kMaxDof>& goal) {
    // Desired velocity: toward the target with room to stop there (targets), or the jog
    // velocity with room to stop before the limit (jogs); one common scale keeps the direction.
    std::array<double, kMaxDof> vd{};
    double scale = 1;
    for (size_t i = 0; i < n; ++i) {
      double cap = vmax_[i];
      if (is_target) {
        const double err = std::clamp(goal[i], lo_[i], hi_[i]) - q_[i];
        vd[i] = err / dt;
        cap = std::min(cap, std::sqrt(2 * amax_[i] * std::abs(err)));
      } else {
        vd[i] = goal[i];
        const double room = vd[i] > 0 ? hi_[i] - q_[i] : q_[i] - lo_[i];
        cap = std::min(cap, std::sqrt(2 * amax_[i] * std::max(0.0, room)));
        cap = std::min(cap, std::max(0.0, room) / dt);
      }
      if (std::abs(vd[i]) > cap) scale = std::min(scale, cap / std::abs(vd[i]));
    }
    for (size_t i = 0; i < n; ++i) vd[i] *= scale;
    // No singularity scaling here: joint-space motion is well defined through singular
    // configurations; it is task-space motion whose joint rates blow up there.
    const double sg = 1.0;
    // Acceleration: one common factor on the change of velocity.
    double accel_scale = 1;
    for (size_t i = 0; i < n; ++i) {
      const double dv = vd[i] * sg - qd_[i];
      if (std::abs(dv) > amax_[i] * dt) accel_scale = std::min(accel_scale, amax_[i] * dt / std::abs(dv));
    }
    for (size_t i = 0; i < n; ++i) v[i] = qd_[i] + (vd[i] * sg - qd_[i]) * accel_scale;
  };

  if (stale || held_.kind == InputKind::none) {
    if (stale) r.status = StepStatus::stale_stopping;
    // Decelerate to rest under the acceleration limit.
    for (size_t i = 0; i < n; ++i) {
      const double dv = std::min(std::abs(qd_[i]), amax_[i] * dt);
      v[i] = qd_[i] - std::copysign(dv, qd_[i]);
    }
  } else if (held_.kind == InputKind::joint_target || held_.kind == InputKind::joint_jog) {
    joint_motion(held_.kind == InputKind::joint_target, held_.joints);
  } else if (held_.kind == InputKind::tool_pose && !has_equality_fixtures_) {
    // An absolute tool pose is a goal: solve it once per cycle (nearest branch to the current
    // command) and move there in joint space under the joint limits. A straight task-space line
    // would crawl out of singular poses (the vertical home is one); the gizmo streams nearby
    // poses, so the tool follows the drag closely anyway. Keep-out regions still slide the goal
    // point along their surface, and the link check below stops any step into one.
    Eigen::Isometry3d Tf = held_.T_base_tool;
    if (!tool_fixtures_.empty()) {
      const FixtureResult fr = apply_fixtures(tool_fixtures_, fk_.T_base_tool.translation(), Tf.translation());
      Tf.translation() = fr.position;
      if (fr.blocked) r.status = StepStatus::blocked_by_fixture;
    }
    solve_tool(*ik_pose_, ik_pose_point_, Tf);
    take_target_reach(r);
    if (ik_result_.nearest < 0) {
      r.status = StepStatus::unreachable;
      if (ik_pose_->method() == IkMethod::numeric) {
        // A bounded numeric solve can miss a target for one cycle mid-motion: brake under the
        // acceleration limit instead of stopping dead (the closed form keeps its hold).
        for (size_t i = 0; i < n; ++i) {
          const double dv = std::min(std::abs(qd_[i]), amax_[i] * dt);
          v[i] = qd_[i] - std::copysign(dv, qd_[i]);
        }
      }
    } else {
      std::array<double, kMaxDof> goal{};
      const JointArray& b = ik_result_.q[static_cast<size_t>(ik_result_.nearest)];
      for (size_t i = 0; i < n; ++i) goal[i] = b[i];
      joint_motion(true, goal);
    }
  } else {
    Eigen::Isometry3d T = held_.T_base_tool;
    const Eigen::Isometry3d& T_now = fk_.T_base_tool;
    if (held_.kind == InputKind::tool_twist) {
      T = T_now;
      const Eigen::Matrix3d& R = T.linear();
      const Eigen::Vector3d lin = held_.twist_in_tool_frame ? Eigen::Vector3d(R * held_.linear_mm_s) : held_.linear_mm_s;
      const Eigen::Vector3d ang = held_.twist_in_tool_frame ? Eigen::Vector3d(R * held_.angular_rad_s) : held_.angular_rad_s;
      T.translation() += lin * dt;
      const double angle = ang.norm() * dt;
      if (angle > 0) T.linear() = Eigen::AngleAxisd(angle, ang.normalized()).toRotationMatrix() * R;
    }
    // Shrink the task-space step (not the joint step) until every joint can make it this
    // cycle: intermediate tool points then stay on plane and line fixtures exactly, and
    // fixtures are re-applied to each shrunk target.
    const Eigen::Quaterniond q_now(T_now.linear()), q_goal(T.linear());
    double f = 1;
    bool found = false, singular_checked = false;
    // The numeric solver costs up to its budget per call: cap the cycle's total IK time.
    const bool numeric = ik_local_->method() == IkMethod::numeric;
    const auto t_cycle = std::chrono::steady_clock::now();
    for (int attempt = 0; attempt < 40 && !found; ++attempt) {
      if (numeric && attempt > 0 &&
          std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t_cycle).count() > limits_.numeric_ik_cycle_budget_us) {
        break;  // hold this cycle (v stays 0)
      }
      Eigen::Isometry3d Tf = T;
      if (f < 1) {
        Tf.translation() = T_now.translation() + f * (T.translation() - T_now.translation());
        Tf.linear() = q_now.slerp(f, q_goal).toRotationMatrix();
      }
      if (!tool_fixtures_.empty()) {
        const FixtureResult fr = apply_fixtures(tool_fixtures_, T_now.translation(), Tf.translation());
        Tf.translation() = fr.position;
        if (fr.blocked) r.status = StepStatus::blocked_by_fixture;
      }
      solve_tool(*ik_local_, ik_local_point_, Tf);
      if (attempt == 0) take_target_reach(r);  // the operator's target itself (later attempts are shrunk steps toward it)
      if (ik_result_.nearest < 0) break;
      const JointArray& b = ik_result_.q[static_cast<size_t>(ik_result_.nearest)];
      double worst = 0;  // largest step / allowed step over the joints
      for (size_t i = 0; i < n; ++i) {
        const double allowed = std::min(vmax_[i], std::abs(qd_[i]) + amax_[i] * dt) * dt;
        worst = std::max(worst, std::abs(std::clamp(b[i], lo_[i], hi_[i]) - q_[i]) / allowed);
      }
      if (worst > 1.0 + 1e-9) {
        f *= std::min(0.9, 0.98 / worst);
        continue;
      }
      for (size_t i = 0; i < n; ++i) v[i] = (std::clamp(b[i], lo_[i], hi_[i]) - q_[i]) / dt;
      if (!singular_checked) {  // slow down in task space too near a singularity
        singular_checked = true;
        for (size_t i = 0; i < n; ++i) q_checked[i] = q_[i] + v[i] * dt;
        forward_kinematics(model_, std::span<const double>(q_checked.data(), n), fk_trial_);
        w_checked = manipulability_of(fk_trial_);
        const double sg = singularity_scale(w_now, w_checked);
        r.speed_scale = sg;
        if (sg < 1) {
          r.status = sg > 0 ? StepStatus::singularity_slowed : StepStatus::singularity_stopped;
          f *= sg;
          if (sg == 0) break;
          continue;
        }
      }
      found = true;
    }
    if (ik_result_.nearest < 0) r.status = StepStatus::unreachable;
    if (!found) v.fill(0);  // hold this cycle
  }

  // Trial step; joint limits; keep-out regions on every link (a step that brings any link
  // closer to an overlap is refused).
  std::array<double, kMaxDof> q_next{};
  bool clamped = false;
  for (size_t i = 0; i < n; ++i) {
    q_next[i] = q_[i] + v[i] * dt;
    if (q_next[i] < lo_[i] || q_next[i] > hi_[i]) {
      q_next[i] = std::clamp(q_next[i], lo_[i], hi_[i]);
      clamped = true;
    }
  }
  // fk_trial_ still holds the singular check's FK when the step lands exactly there.
  const bool at_checked = w_checked >= 0 && std::equal(q_checked.begin(), q_checked.begin() + static_cast<std::ptrdiff_t>(n), q_next.begin());
  if (!at_checked) forward_kinematics(model_, std::span<const double>(q_next.data(), n), fk_trial_);
  if (!fixtures_.empty()) {
    const double c_now = !std::isnan(clearance_current_) ? clearance_current_ : clearance(fk_);
    const double c_next = clearance(fk_trial_);
    clearance_current_ = c_next;
    if (c_next < 0 && c_next < c_now - 1e-12) {
      r.status = StepStatus::blocked_by_fixture;
      q_next = q_;
      forward_kinematics(model_, std::span<const double>(q_next.data(), n), fk_trial_);
      clearance_current_ = c_now;
    }
  }
  // The clearance guard: the real collision geometry against the scene and the arm itself.
  if (guard_ && r.status != StepStatus::blocked_by_fixture &&
      !std::equal(q_next.begin(), q_next.begin() + static_cast<std::ptrdiff_t>(n), q_.begin())) {
    const double stop = limits_.clearance_stop_mm, slow = limits_.clearance_slow_mm;
    const double c_now = !std::isnan(guard_current_) ? guard_current_ : guard_->clearance_mm(q_commanded());
    double c_next = guard_->clearance_mm(std::span<const double>(q_next.data(), n));
    const double fall = c_now - c_next;  // how much closer this step comes
    if (guard_slowing_ && fall > 1e-6 && c_now < slow && slow > stop) {
      const double f = std::clamp((c_now - stop) / (slow - stop), 0.0, 1.0);
      const double allowed = std::max(limits_.clearance_min_approach_mm_s, f * limits_.clearance_approach_mm_s) * dt;
      if (fall > allowed) {
        const double scale = allowed / fall;  // the clearance is locally linear in the step
        for (size_t i = 0; i < n; ++i) q_next[i] = q_[i] + scale * (q_next[i] - q_[i]);
        forward_kinematics(model_, std::span<const double>(q_next.data(), n), fk_trial_);
        c_next = guard_->clearance_mm(std::span<const double>(q_next.data(), n));
        r.clearance_scale = scale;
        if (r.status == StepStatus::holding) r.status = StepStatus::clearance_slowed;
      }
    }
    // Coming closer than the stop distance is refused; moving away (or along) always allowed.
    if (c_next < stop - 1e-6 && c_next < c_now - 1e-9) {
      r.status = StepStatus::blocked_by_collision;
      r.clearance_scale = 0;
      q_next = q_;
      forward_kinematics(model_, std::span<const double>(q_next.data(), n), fk_trial_);
      c_next = c_now;
    }
    guard_current_ = c_next;
  }
  double moved = 0;
  for (size_t i = 0; i < n; ++i) {
    qd_[i] = (q_next[i] - q_[i]) / dt;
    moved = std::max(moved, std::abs(q_next[i] - q_[i]));
    q_[i] = q_next[i];
  }
  std::swap(fk_, fk_trial_);
  // The step usually lands exactly where the singular check looked: reuse that w.
  const bool same = at_checked && r.status != StepStatus::blocked_by_fixture && r.status != StepStatus::blocked_by_collision &&
                    r.clearance_scale == 1;
  r.manipulability = same ? w_checked : manipulability_of(fk_);
  w_current_ = r.manipulability;
  if (r.status == StepStatus::holding) {
    if (clamped) r.status = StepStatus::limit_reached;
    else if (moved > 0) r.status = StepStatus::moving;
  }
  return r;
}

}  // namespace telearm::motion
