// The IK entry point for any model: the closed form when the model belongs to its family
// (spherical_wrist_arm_of matches and no other mode was asked for), otherwise the numeric
// solver; both write the same IkResult, and method() says which one runs.
#pragma once

#include "telearm/kinematics/ik_analytic.hpp"
#include "telearm/kinematics/ik_numeric.hpp"

#include <optional>
#include <string>

namespace telearm {

enum class IkMethod : std::uint8_t { closed_form, numeric };
const char* to_string(IkMethod m) noexcept;

struct IkSolverOptions {
  /// Unset: full pose for 6+ joints, position + approach axis for 5, position only below; the
  /// closed form (its own restricted-workspace rules) when the family matches.
  std::optional<IkMode> mode;
  NumericIkOptions numeric;  // its `mode` field is replaced by the resolved mode
  bool allow_closed_form = true;
};

/// The mode used when none is asked for (see IkSolverOptions::mode).
IkMode default_ik_mode(const RobotModel& model) noexcept;

class IkSolver {
 public:
  /// Keeps a reference to model (it must outlive the solver). Throws std::invalid_argument on
  /// bad numeric options or a model the numeric solver cannot take.
  explicit IkSolver(const RobotModel& model, IkSolverOptions options = {});

  IkMethod method() const noexcept { return closed_form_ ? IkMethod::closed_form : IkMethod::numeric; }
  IkMode mode() const noexcept { return mode_; }
  /// One line for logs and the CLI, e.g. "closed form (spherical-wrist thesis family)".
  std::string description() const;

  /// Not const: the numeric path uses the solver's workspace (one solver per thread).
  void solve(const Eigen::Isometry3d& T_base_tool_target, std::span<const double> seed, IkResult& out,
             NumericIkStats* stats = nullptr) noexcept;

 private:
  IkMode mode_;
  std::optional<AnalyticIk> closed_form_;
  std::optional<NumericIk> numeric_;
  std::optional<NumericIkWorkspace> workspace_;
};

}  // namespace telearm
