// Planner: joint-space motion planning around the scene with OMPL (RRT-Connect by default;
// RRT*, PRM and KPIECE by name), validity and motion checks through the CollisionChecker, path
// shortcutting and smoothing, and a timed trajectory under per-joint velocity and acceleration
// limits. Goals as joints or as a tool pose (every closed-form IK branch, or several seeded
// numeric solutions; only collision-free ones are kept). Deterministic for a given request seed
// (RRT-Connect; the samplers and the simplifier are seeded per request). docs/planning.md.
// Angles in rad, times in s, lengths in mm.
#pragma once

#include "telearm/motion/trajectory.hpp"
#include "telearm/planning/collision_checker.hpp"

#include <Eigen/Geometry>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace telearm::planning {

enum class PlanStatus : std::uint8_t { ok, no_path, start_invalid, goal_invalid, bad_request };
const char* to_string(PlanStatus s) noexcept;

/// The planners that can be named in PlanRequest::algorithm.
std::vector<std::string> planner_names();  // "rrt_connect", "rrt_star", "prm", "kpiece"

struct PlanRequest {
  Eigen::VectorXd start;                     // dof joint values
  std::optional<Eigen::VectorXd> goal_q;     // exactly one of goal_q and goal_pose
  std::optional<Eigen::Isometry3d> goal_pose;  // the tool pose in the base frame (mm)
  std::string algorithm = "rrt_connect";
  double time_budget_s = 1.0;                // for the planner itself (IK and simplification come on top)
  bool simplify = true;                      // OMPL's vertex reduction and shortcutting (motion-checked)
  /// Then OMPL's B-spline smoothing (motion-checked too). Off by default: it adds waypoints, and
  /// TimedPath stops at every waypoint, so a smoothed path takes longer to run.
  bool smooth = false;
  std::uint32_t seed = 1;                    // the samplers' and the simplifier's seed
};

struct PlannerOptions {
  /// The motion check step: OMPL's DiscreteMotionValidator checks states at most this far apart
  /// (joint-space Euclidean distance, so no joint moves more between two checks).
  double motion_step_rad = M_PI / 180;
  /// Arm bodies are grown by this much in every planning check. Unset: the sound bound
  /// motion_step_rad / 2 * |R|_2, R_i the reach beyond joint i (docs/planning.md): no point of
  /// the arm then moves farther than that between two checked states, so a path valid at the
  /// check points is collision-free between them (for the scene; 2x for self pairs).
  std::optional<double> padding_mm;
  /// The returned path is re-checked (without padding) at this finer step; a path that fails
  /// falls back to the unsimplified one, and no_path if that fails too.
  double verify_step_rad = 0.1 * M_PI / 180;
  /// Per-joint limits for the timed trajectory; empty or 0 entries: the model's max_velocity,
  /// else 1 rad/s; acceleration 4 rad/s^2 (ServoLimits' defaults, motion/teleop_servo.hpp).
  Eigen::VectorXd max_velocity_rad_s, max_acceleration_rad_s2;
  /// Numeric IK (URDF arms): solutions collected from the start, home and this many seeded
  /// random seeds, up to kMaxIkBranches distinct ones.
  int numeric_ik_seeds = 8;
  std::uint64_t ik_seed = 0x15ee;
};

/// Rest-to-rest trapezoidal motion along every path segment in turn (motion::JointMove, each
/// joint synchronised to the slowest): the arm follows the checked polyline exactly and stops
/// at every waypoint (no blending, so no corner leaves the checked segments).
class TimedPath {
 public:
  TimedPath() = default;
  /// Throws std::invalid_argument for fewer than 1 waypoint or bad limits (JointMove).
  TimedPath(const std::vector<Eigen::VectorXd>& waypoints, const Eigen::VectorXd& v_max, const Eigen::VectorXd& a_max);
  double duration() const noexcept { return t_end_.empty() ? 0 : t_end_.back(); }
  int segments() const noexcept { return static_cast<int>(moves_.size()); }
  /// q, qd, qdd sized dof; t clamped to [0, duration()].
  void sample(double t, Eigen::VectorXd& q, Eigen::VectorXd& qd, Eigen::VectorXd& qdd) const noexcept;
  Eigen::VectorXd sample(double t) const;

 private:
  std::vector<motion::JointMove> moves_;
  std::vector<double> t_end_;
  Eigen::VectorXd last_;
};

struct PlanResult {
  PlanStatus status = PlanStatus::bad_request;
  std::string message;                    // what went wrong (names the pair for start_invalid), or a summary
  std::string algorithm;
  std::vector<Eigen::VectorXd> waypoints;  // start .. goal, after simplification
  int raw_waypoints = 0;                  // as the planner returned them
  TimedPath trajectory;
  double planning_time_s = 0;             // the whole call: IK, planning, simplification, re-check
  double solve_time_s = 0;                // OMPL's solve alone
  int goals_tried = 0, goals_valid = 0;   // pose goals: IK solutions found / collision-free
  long long checks = 0;                   // validity checks made
  Invalidity start_why;                   // start_invalid: why
};

class Planner {
 public:
  /// Keeps the checker (and through it the model and the scene). Throws std::invalid_argument
  /// for bad options (non-positive steps, limits of the wrong size or <= 0).
  explicit Planner(std::shared_ptr<const CollisionChecker> checker, PlannerOptions options = {});
  ~Planner();
  Planner(const Planner&) = delete;
  Planner& operator=(const Planner&) = delete;

  /// Plans; never throws for a bad request (status bad_request with a message). One plan at a
  /// time per Planner (it owns the checking workspaces).
  PlanResult plan(const PlanRequest& request);

  /// The padding in use (see PlannerOptions::padding_mm), mm.
  double padding_mm() const noexcept;
  const CollisionChecker& checker() const noexcept { return *strict_; }
  /// Every state at most `step_rad` apart along the polyline valid for the unpadded checker.
  bool path_valid(const std::vector<Eigen::VectorXd>& waypoints, double step_rad, Invalidity* why = nullptr) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::shared_ptr<const CollisionChecker> strict_;
};

/// Every distinct IK solution of the tool pose inside the joint limits (poses out of reach give
/// none; for 5-joint arms a reachable point with an orientation the arm cannot take counts, at
/// the nearest orientation): every closed-form branch, or numeric solutions from `start`, home
/// and options.numeric_ik_seeds seeded random seeds (up to kMaxIkBranches). Not checked for
/// collisions. `ik_description`, when given, names the IK used.
std::vector<Eigen::VectorXd> ik_candidates(const RobotModel& robot, const Eigen::Isometry3d& T_base_tool, const Eigen::VectorXd& start,
                                           const PlannerOptions& options, std::string* ik_description = nullptr);

/// Every state at most `step_rad` apart along the polyline valid for `checker` (Planner::path_valid
/// without a planner: e.g. a kept plan re-checked against a changed scene).
bool path_valid(const CollisionChecker& checker, CheckerWorkspace& ws, const std::vector<Eigen::VectorXd>& waypoints, double step_rad,
                Invalidity* why = nullptr);

/// The reach bound R of each actuated joint (mm, or 1 for prismatic joints): no arm body point
/// is farther than R_i from joint i's axis. Used for the sound padding.
Eigen::VectorXd reach_bounds_mm(const CollisionModel& model);

}  // namespace telearm::planning
