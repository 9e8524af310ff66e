// IK facade: the solver choice is made once, at construction, from the model's structure.
#include "telearm/kinematics/ik_solver.hpp"

#include <fmt/format.h>

namespace telearm {

const char* to_string(IkMethod m) noexcept { return m == IkMethod::closed_form ? "closed_form" : "numeric"; }

IkMode default_ik_mode(const RobotModel& model) noexcept {
  return model.dof() >= 6 ? IkMode::full_pose : model.dof() == 5 ? IkMode::position_approach : IkMode::position_only;
}

IkSolver::IkSolver(const RobotModel& model, IkSolverOptions options)
    : mode_(options.mode.value_or(default_ik_mode(model))) {
  // The closed form solves the full pose (six joints) or its own nearest-orientation rule (five);
  // an explicitly requested other mode goes to the numeric solver.
  const bool mode_fits = !options.mode || *options.mode == IkMode::full_pose;
  if (options.allow_closed_form && mode_fits) {
    if (const auto arm = spherical_wrist_arm_of(model)) {
      closed_form_.emplace(*arm);
      if (!options.mode && arm->five_dof) mode_ = IkMode::full_pose;
      return;
    }
  }
  options.numeric.mode = mode_;
  numeric_.emplace(model, options.numeric);
  workspace_.emplace(model);
}

std::string IkSolver::description() const {
  if (closed_form_) return "closed form (spherical-wrist thesis family)";
  const NumericIkOptions& o = numeric_->options();
  return fmt::format("numeric (Levenberg-Marquardt with random restarts, mode {}, budget {} us, at most {} attempts)",
                     to_string(mode_), o.time_budget_us, o.max_attempts);
}

void IkSolver::solve(const Eigen::Isometry3d& T_base_tool_target, std::span<const double> seed, IkResult& out,
                     NumericIkStats* stats) noexcept {
  if (closed_form_) {
    closed_form_->solve(T_base_tool_target, seed, out);
    if (stats) *stats = NumericIkStats{};
    return;
  }
  numeric_->solve(T_base_tool_target, seed, *workspace_, out, stats);
}

}  // namespace telearm
