// Closed-form inverse kinematics for the thesis arm family (docs/thesis.md §2-3): a vertical base axis,
// a planar shoulder-elbow pair and a spherical wrist, in six joints or in five with the
// virtual forearm roll q4 locked at 0. Also the restricted workspace: an unreachable target is
// replaced by the nearest reachable pose, and the result says how it was changed.
//
// Every branch is always written, in a stable slot order, with a status per slot
// (opw_kinematics' habit); nothing here returns NaN or allocates.
#pragma once

#include "telearm/model/robot_model.hpp"

#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <optional>
#include <span>

namespace telearm {

constexpr int kMaxIkBranches = 8;
constexpr int kMaxDof = 8;
using JointArray = std::array<double, kMaxDof>;

/// What the solver did with the target, worst first wins.
enum class Reachability : std::uint8_t {
  exact,                 // the target pose itself
  orientation_adjusted,  // same tool point, nearest orientation the arm can take there
  position_clamped,      // tool point out of reach: nearest reachable point (and orientation)
  unreachable,           // no branch satisfies the joint limits
};
const char* to_string(Reachability r) noexcept;

enum class BranchStatus : std::uint8_t { valid, unreachable, outside_limits };
const char* to_string(BranchStatus s) noexcept;

struct IkResult {
  Reachability reachability = Reachability::unreachable;
  Eigen::Isometry3d T_base_tool_solved = Eigen::Isometry3d::Identity();  // what the branches reach
  double position_residual_mm = 0;       // |p_solved - p_target|
  double orientation_residual_rad = 0;   // angle of R_target^T R_solved
  int dof = 0;
  int branch_count = 0;                  // 8 (six joints) or 4 (five joints)
  int nearest = -1;                      // valid slot nearest the seed, -1 if none
  std::array<JointArray, kMaxIkBranches> q{};  // joint values (rad), unwrapped toward the seed
  std::array<BranchStatus, kMaxIkBranches> status{};
  int valid_count() const noexcept;
};

/// Parameters of the family (a plain struct, separate from the solver).
struct SphericalWristArm {
  double d1_mm = 0;  // shoulder height above the base frame
  double a2_mm = 0, a3_mm = 0, d6_mm = 0;
  bool five_dof = false;                   // q4 locked at 0
  std::array<double, 6> theta_offset_rad{};  // DH theta = q + offset
  std::array<double, 6> min_rad{}, max_rad{};
};

/// The family's parameters when `model` belongs to it (standard DH rows with
/// alpha = 90, 0, -90, 90, 90, 0 deg; a = 0, a2, a3, 0, 0, 0; d = d1, 0, 0, 0, 0, d6; identity
/// tool transform; row 4 revolute, or fixed at theta 0 for the five-joint arm).
std::optional<SphericalWristArm> spherical_wrist_arm_of(const RobotModel& model);

class AnalyticIk {
 public:
  /// Throws std::invalid_argument when the model is not of the family.
  explicit AnalyticIk(const RobotModel& model);
  explicit AnalyticIk(const SphericalWristArm& arm) : arm_(arm) {}

  /// seed: dof joint values (rad); branch angles are unwrapped toward it, singular joints
  /// (q1 on the base axis, q4 at q5 = 0) keep its value, and `nearest` is measured from it.
  void solve(const Eigen::Isometry3d& T_base_tool_target, std::span<const double> seed, IkResult& out) const noexcept;

  const SphericalWristArm& arm() const noexcept { return arm_; }
  int dof() const noexcept { return arm_.five_dof ? 5 : 6; }

 private:
  SphericalWristArm arm_;
};

}  // namespace telearm
