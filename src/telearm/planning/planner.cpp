// Joint-space planning over OMPL (see planner.hpp).
#include "telearm/planning/planner.hpp"

#include "telearm/kinematics/ik_solver.hpp"

#include <ompl/base/DiscreteMotionValidator.h>
#include <ompl/base/ProblemDefinition.h>
#include <ompl/base/SpaceInformation.h>
#include <ompl/base/StateValidityChecker.h>
#include <ompl/base/goals/GoalStates.h>
#include <ompl/base/spaces/RealVectorStateSpace.h>
#include <ompl/geometric/PathGeometric.h>
#include <ompl/geometric/PathSimplifier.h>
#include <ompl/geometric/planners/kpiece/KPIECE1.h>
#include <ompl/geometric/planners/prm/PRM.h>
#include <ompl/geometric/planners/rrt/RRTConnect.h>
#include <ompl/geometric/planners/rrt/RRTstar.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <random>
#include <stdexcept>

#include <fmt/format.h>
#include <fmt/ranges.h>

namespace telearm::planning {
namespace ob = ompl::base;
namespace og = ompl::geometric;
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// OMPL prints to stdout by default; the station's log is not the place for planner chatter, and
// every failure OMPL can report is turned into a PlanStatus with a message here. The global seed
// is set once, before any OMPL generator exists, so the planners' own generators are
// reproducible from process start too (the samplers and the simplifier get per-request seeds).
void ompl_once() {
  static std::once_flag flag;
  std::call_once(flag, [] {
    ompl::msg::noOutputHandler();
    ompl::msg::setLogLevel(ompl::msg::LOG_NONE);
    ompl::RNG::setSeed(0x15);
  });
}

class SeededSampler : public ob::RealVectorStateSampler {
 public:
  SeededSampler(const ob::StateSpace* space, std::uint32_t seed) : ob::RealVectorStateSampler(space) { rng_.setLocalSeed(seed); }
};

class SeededSimplifier : public og::PathSimplifier {
 public:
  SeededSimplifier(const ob::SpaceInformationPtr& si, std::uint32_t seed) : og::PathSimplifier(si) { rng_.setLocalSeed(seed); }
};

Eigen::VectorXd to_vector(const ob::State* s, int dof) {
  const auto* r = s->as<ob::RealVectorStateSpace::StateType>();
  return Eigen::Map<const Eigen::VectorXd>(r->values, dof);
}

}  // namespace

const char* to_string(PlanStatus s) noexcept {
  switch (s) {
    case PlanStatus::ok: return "ok";
    case PlanStatus::no_path: return "no_path";
    case PlanStatus::start_invalid: return "start_invalid";
    case PlanStatus::goal_invalid: return "goal_invalid";
    case PlanStatus::bad_request: return "bad_request";
  }
  return "?";
}

std::vector<std::string> planner_names() { return {"rrt_connect", "rrt_star", "prm", "kpiece"}; }

// --- TimedPath ---------------------------------------------------------------------------------

TimedPath::TimedPath(const std::vector<Eigen::VectorXd>& waypoints, const Eigen::VectorXd& v_max, const Eigen::VectorXd& a_max) {
  if (waypoints.empty()) throw std::invalid_argument("timed path: expected at least one waypoint, got none");
  last_ = waypoints.back();
  double t = 0;
  for (size_t i = 1; i < waypoints.size(); ++i) {
    moves_.emplace_back(waypoints[i - 1], waypoints[i], v_max, a_max);
    t += moves_.back().duration();
    t_end_.push_back(t);
  }
}

void TimedPath::sample(double t, Eigen::VectorXd& q, Eigen::VectorXd& qd, Eigen::VectorXd& qdd) const noexcept {
  if (moves_.empty()) {
    q = last_;
    qd.setZero();
    qdd.setZero();
    return;
  }
  const auto it = std::lower_bound(t_end_.begin(), t_end_.end(), t);
  const size_t k = it == t_end_.end() ? moves_.size() - 1 : static_cast<size_t>(it - t_end_.begin());
  const double t0 = k == 0 ? 0 : t_end_[k - 1];
  moves_[k].sample(std::clamp(t - t0, 0.0, moves_[k].duration()), q, qd, qdd);
}

Eigen::VectorXd TimedPath::sample(double t) const {
  Eigen::VectorXd q = last_, qd(last_.size()), qdd(last_.size());
  sample(t, q, qd, qdd);
  return q;
}

// --- reach bound -------------------------------------------------------------------------------

Eigen::VectorXd reach_bounds_mm(const CollisionModel& model) {
  const RobotModel& robot = model.robot();
  double body_extent = 0;  // the farthest body point from its frame (jaw offsets included)
  for (const CollisionLink& l : model.links())
    for (const CollisionBody& b : l.bodies) {
      double e = b.bound_radius_mm;
      if (l.placement == LinkPlacement::segment) e = l.capsule_radius_mm;
      else e += (l.T_frame_link * (b.T_link_body * b.bound_center_mm)).norm();
      if (l.placement == LinkPlacement::jaw && robot.gripper())
        e += robot.gripper()->T_frame_joint.translation().norm() + robot.gripper()->T_after.translation().norm();
      body_extent = std::max(body_extent, e);
    }
  Eigen::VectorXd R(robot.dof());
  for (int i = 0; i < robot.dof(); ++i) {
    if (robot.actuated_joint(i).type == JointType::prismatic) {
      R[i] = 1;  // mm per mm
      continue;
    }
    double chain = robot.T_flange_tool().translation().norm();
    for (size_t k = static_cast<size_t>(robot.joint_index(i)); k < robot.joints().size(); ++k)
      chain += robot.joints()[k].T_before.translation().norm() + robot.joints()[k].T_after.translation().norm();
    R[i] = chain + body_extent;
  }
  return R;
}

// --- Planner -----------------------------------------------------------------------------------

struct Planner::Impl {
  PlannerOptions options;
  std::shared_ptr<const CollisionChecker> strict, padded;
  mutable CheckerWorkspace strict_ws, padded_ws;
  Eigen::VectorXd v_max, a_max;
  double padding = 0;
  int dof = 0;
  // States this close (joint space) to the start or a goal are checked without padding: those
  // were checked exactly, and a start resting near a surface must still be able to leave.
  std::vector<Eigen::VectorXd> exempt;

  Impl(std::shared_ptr<const CollisionChecker> s, std::shared_ptr<const CollisionChecker> p, PlannerOptions o)
      : options(std::move(o)), strict(std::move(s)), padded(std::move(p)), strict_ws(*strict), padded_ws(*padded) {}

  bool planning_valid(std::span<const double> q) {
    const Eigen::Map<const Eigen::VectorXd> v(q.data(), static_cast<Eigen::Index>(q.size()));
    for (const Eigen::VectorXd& e : exempt)
      if ((v - e).norm() <= options.motion_step_rad) return strict->is_valid(q, strict_ws);
    return padded->is_valid(q, padded_ws);
  }
};

namespace {
class Validity : public ob::StateValidityChecker {
 public:
  Validity(const ob::SpaceInformationPtr& si, std::function<bool(std::span<const double>)> f, int dof)
      : ob::StateValidityChecker(si), f_(std::move(f)), dof_(dof) {}
  bool isValid(const ob::State* s) const override {
    const auto* r = s->as<ob::RealVectorStateSpace::StateType>();
    return f_(std::span<const double>(r->values, static_cast<size_t>(dof_)));
  }

 private:
  std::function<bool(std::span<const double>)> f_;
  int dof_;
};
}  // namespace

std::vector<Eigen::VectorXd> ik_candidates(const RobotModel& robot, const Eigen::Isometry3d& T_base_tool, const Eigen::VectorXd& start,
                                           const PlannerOptions& options, std::string* ik_description) {
  const int dof = robot.dof();
  IkSolverOptions ik_options;
  ik_options.numeric.max_solutions = kMaxIkBranches;
  IkSolver ik(robot, ik_options);
  if (ik_description) *ik_description = ik.description();
  std::vector<Eigen::VectorXd> candidates;
  if (start.size() != dof) return candidates;
  auto collect = [&](const Eigen::VectorXd& seed) {
    IkResult res;
    ik.solve(T_base_tool, as_span(seed), res);
    if (res.reachability > Reachability::orientation_adjusted) return;  // the pose itself is out of reach
    for (int b = 0; b < res.branch_count; ++b) {
      if (res.status[static_cast<size_t>(b)] != BranchStatus::valid) continue;
      const Eigen::VectorXd q = Eigen::Map<const Eigen::VectorXd>(res.q[static_cast<size_t>(b)].data(), dof);
      if (std::none_of(candidates.begin(), candidates.end(), [&](const Eigen::VectorXd& c) { return (c - q).norm() < 1e-3; }))
        candidates.push_back(q);
    }
  };
  collect(start);
  if (ik.method() == IkMethod::numeric) {
    // Several seeds: the start, home and seeded random ones, for several distinct solutions.
    collect(robot.home());
    std::mt19937_64 rng(options.ik_seed);
    Eigen::VectorXd seed(dof);
    for (int k = 0; k < options.numeric_ik_seeds && static_cast<int>(candidates.size()) < kMaxIkBranches; ++k) {
      for (int j = 0; j < dof; ++j)
        seed[j] = std::uniform_real_distribution<double>(robot.actuated_joint(j).min, robot.actuated_joint(j).max)(rng);
      collect(seed);
    }
  }
  return candidates;
}

Planner::Planner(std::shared_ptr<const CollisionChecker> checker, PlannerOptions options) : strict_(std::move(checker)) {
  ompl_once();
  if (!strict_) throw std::invalid_argument("planner: no collision checker given");
  if (!(options.motion_step_rad > 0) || !std::isfinite(options.motion_step_rad))
    throw std::invalid_argument(fmt::format("planner: motion_step_rad must be a finite number > 0, got {}", options.motion_step_rad));
  if (!(options.verify_step_rad > 0) || !std::isfinite(options.verify_step_rad))
    throw std::invalid_argument(fmt::format("planner: verify_step_rad must be a finite number > 0, got {}", options.verify_step_rad));
  if (options.padding_mm && (!std::isfinite(*options.padding_mm) || *options.padding_mm < 0))
    throw std::invalid_argument(fmt::format("planner: padding_mm must be a finite number >= 0, got {}", *options.padding_mm));
  const RobotModel& robot = strict_->model().robot();
  const int dof = robot.dof();
  auto limits = [&](const Eigen::VectorXd& given, const char* field, auto fallback) {
    if (given.size() != 0 && given.size() != dof)
      throw std::invalid_argument(fmt::format("planner: {} must have {} entries (one a joint) or none, got {}", field, dof, given.size()));
    Eigen::VectorXd out(dof);
    for (int j = 0; j < dof; ++j) {
      const double v = given.size() ? given[j] : 0.0;
      if (!std::isfinite(v) || v < 0) throw std::invalid_argument(fmt::format("planner: {}[{}] must be a finite number >= 0 (0: default), got {}", field, j, v));
      out[j] = v > 0 ? v : fallback(j);
    }
    return out;
  };
  const Eigen::VectorXd v_max = limits(options.max_velocity_rad_s, "max_velocity_rad_s", [&](int j) {
    const double m = robot.actuated_joint(j).max_velocity;
    return m > 0 ? m : 1.0;
  });
  const Eigen::VectorXd a_max = limits(options.max_acceleration_rad_s2, "max_acceleration_rad_s2", [](int) { return 4.0; });
  const double padding = options.padding_mm.value_or(options.motion_step_rad / 2 * reach_bounds_mm(strict_->model()).norm());
  CheckerOptions padded_options = strict_->options();
  padded_options.padding_mm = strict_->options().padding_mm + padding;
  padded_options.gripper_value = strict_->gripper_value();
  auto padded = std::make_shared<const CollisionChecker>(strict_->model_ptr(), strict_->scene(), padded_options);
  impl_ = std::make_unique<Impl>(strict_, std::move(padded), std::move(options));
  impl_->v_max = v_max;
  impl_->a_max = a_max;
  impl_->padding = padding;
  impl_->dof = dof;
}

Planner::~Planner() = default;

double Planner::padding_mm() const noexcept { return impl_->padding; }

bool path_valid(const CollisionChecker& checker, CheckerWorkspace& ws, const std::vector<Eigen::VectorXd>& waypoints, double step_rad,
                Invalidity* why) {
  for (size_t i = 0; i < waypoints.size(); ++i) {
    if (!checker.is_valid(as_span(waypoints[i]), ws, why)) return false;
    if (i == 0) continue;
    const Eigen::VectorXd d = waypoints[i] - waypoints[i - 1];
    const int n = static_cast<int>(std::ceil(d.norm() / step_rad));
    Eigen::VectorXd q(d.size());
    for (int k = 1; k < n; ++k) {
      q = waypoints[i - 1] + (static_cast<double>(k) / n) * d;
      if (!checker.is_valid(as_span(q), ws, why)) return false;
    }
  }
  return true;
}

bool Planner::path_valid(const std::vector<Eigen::VectorXd>& waypoints, double step_rad, Invalidity* why) const {
  return planning::path_valid(*strict_, impl_->strict_ws, waypoints, step_rad, why);
}

PlanResult Planner::plan(const PlanRequest& request) {
  const auto t0 = Clock::now();
  Impl& im = *impl_;
  const RobotModel& robot = strict_->model().robot();
  const int dof = im.dof;
  PlanResult r;
  r.algorithm = request.algorithm;
  const long long checks0 = im.strict_ws.checks + im.padded_ws.checks;
  auto finish = [&](PlanStatus status, std::string message) {
    r.status = status;
    r.message = std::move(message);
    r.planning_time_s = seconds_since(t0);
    r.checks = im.strict_ws.checks + im.padded_ws.checks - checks0;
    return r;
  };
  // The request itself.
  const std::vector<std::string> names = planner_names();
  if (std::find(names.begin(), names.end(), request.algorithm) == names.end())
    return finish(PlanStatus::bad_request, fmt::format("unknown algorithm '{}': expected one of {}", request.algorithm, names));
  if (!(request.time_budget_s > 0) || !std::isfinite(request.time_budget_s))
    return finish(PlanStatus::bad_request, fmt::format("time_budget_s must be a finite number > 0, got {}", request.time_budget_s));
  if (request.start.size() != dof) return finish(PlanStatus::bad_request, fmt::format("start: expected {} joint values, got {}", dof, request.start.size()));
  if (!request.start.allFinite()) return finish(PlanStatus::bad_request, "start: every joint value must be a finite number");
  if (request.goal_q.has_value() == request.goal_pose.has_value())
    return finish(PlanStatus::bad_request, "expected exactly one goal: joint values (goal_q) or a tool pose (goal_pose)");
  if (request.goal_q && request.goal_q->size() != dof)
    return finish(PlanStatus::bad_request, fmt::format("goal_q: expected {} joint values, got {}", dof, request.goal_q->size()));
  if (request.goal_q && !request.goal_q->allFinite()) return finish(PlanStatus::bad_request, "goal_q: every joint value must be a finite number");
  if (request.goal_pose && !request.goal_pose->matrix().allFinite()) return finish(PlanStatus::bad_request, "goal_pose: must be finite");

  // The start, exactly (no padding).
  if (!strict_->is_valid(as_span(request.start), im.strict_ws, &r.start_why))
    return finish(PlanStatus::start_invalid, "start: " + strict_->describe(r.start_why, as_span(request.start)));

  // The goals: the joint goal, or every collision-free IK solution of the pose.
  std::vector<Eigen::VectorXd> goals;
  if (request.goal_q) {
    Invalidity why;
    r.goals_tried = 1;
    if (!strict_->is_valid(as_span(*request.goal_q), im.strict_ws, &why))
      return finish(PlanStatus::goal_invalid, "goal: " + strict_->describe(why, as_span(*request.goal_q)));
    goals.push_back(*request.goal_q);
  } else {
    std::string ik_text;
    const std::vector<Eigen::VectorXd> candidates = ik_candidates(robot, *request.goal_pose, request.start, im.options, &ik_text);
    r.goals_tried = static_cast<int>(candidates.size());
    if (candidates.empty())
      return finish(PlanStatus::goal_invalid, fmt::format("goal pose: no IK solution inside the joint limits ({})", ik_text));
    std::vector<std::string> reasons;
    for (size_t c = 0; c < candidates.size(); ++c) {
      Invalidity why;
      if (strict_->is_valid(as_span(candidates[c]), im.strict_ws, &why)) goals.push_back(candidates[c]);
      else reasons.push_back(fmt::format("solution {}: {}", c, strict_->describe(why, as_span(candidates[c]))));
    }
    if (goals.empty())
      return finish(PlanStatus::goal_invalid, fmt::format("goal pose: none of its {} IK solutions is collision-free ({})", candidates.size(), fmt::join(reasons, "; ")));
  }
  r.goals_valid = static_cast<int>(goals.size());
  for (const Eigen::VectorXd& g : goals)
    if ((g - request.start).norm() < 1e-9) {  // already there
      r.waypoints = {request.start};
      r.raw_waypoints = 1;
      r.trajectory = TimedPath(r.waypoints, im.v_max, im.a_max);
      return finish(PlanStatus::ok, "already at the goal");
    }

  // OMPL: the joint box, our checks, the motion step.
  auto space = std::make_shared<ob::RealVectorStateSpace>(static_cast<unsigned>(dof));
  ob::RealVectorBounds bounds(static_cast<unsigned>(dof));
  for (int j = 0; j < dof; ++j) {
    bounds.setLow(static_cast<unsigned>(j), robot.actuated_joint(j).min);
    bounds.setHigh(static_cast<unsigned>(j), robot.actuated_joint(j).max);
  }
  space->setBounds(bounds);
  std::uint32_t sampler_seed = request.seed;
  space->setStateSamplerAllocator([&sampler_seed](const ob::StateSpace* s) { return std::make_shared<SeededSampler>(s, sampler_seed++); });
  auto si = std::make_shared<ob::SpaceInformation>(space);
  im.exempt = goals;
  im.exempt.push_back(request.start);
  si->setStateValidityChecker(std::make_shared<Validity>(si, [&im](std::span<const double> q) { return im.planning_valid(q); }, dof));
  si->setStateValidityCheckingResolution(im.options.motion_step_rad / space->getMaximumExtent());
  si->setMotionValidator(std::make_shared<ob::DiscreteMotionValidator>(si));
  si->setup();
  auto pdef = std::make_shared<ob::ProblemDefinition>(si);
  {
    ob::ScopedState<> s(space);
    for (int j = 0; j < dof; ++j) s[static_cast<unsigned>(j)] = request.start[j];
    pdef->addStartState(s);
    auto goal_states = std::make_shared<ob::GoalStates>(si);
    for (const Eigen::VectorXd& g : goals) {
      ob::ScopedState<> gs(space);
      for (int j = 0; j < dof; ++j) gs[static_cast<unsigned>(j)] = g[j];
      goal_states->addState(gs);
    }
    pdef->setGoal(goal_states);
  }
  ob::PlannerPtr planner;
  if (request.algorithm == "rrt_connect") planner = std::make_shared<og::RRTConnect>(si);
  else if (request.algorithm == "rrt_star") planner = std::make_shared<og::RRTstar>(si);
  else if (request.algorithm == "prm") planner = std::make_shared<og::PRM>(si);
  else planner = std::make_shared<og::KPIECE1>(si);
  planner->setProblemDefinition(pdef);
  planner->setup();
  const auto ts = Clock::now();
  const ob::PlannerStatus solved = planner->solve(ob::timedPlannerTerminationCondition(request.time_budget_s));
  r.solve_time_s = seconds_since(ts);
  if (solved != ob::PlannerStatus::EXACT_SOLUTION || !pdef->hasExactSolution())
    return finish(PlanStatus::no_path, fmt::format("no path found within {:.3f} s ({}, {})", request.time_budget_s, request.algorithm, solved.asString()));

  auto& path = *pdef->getSolutionPath()->as<og::PathGeometric>();
  std::vector<Eigen::VectorXd> raw;
  for (const ob::State* s : path.getStates()) raw.push_back(to_vector(s, dof));
  r.raw_waypoints = static_cast<int>(raw.size());
  std::vector<Eigen::VectorXd> simplified = raw;
  if (request.simplify) {
    // OMPL's shortcutting: every change is motion-checked through the validator above.
    SeededSimplifier simplifier(si, request.seed);
    simplifier.reduceVertices(path);
    simplifier.shortcutPath(path);
    simplifier.collapseCloseVertices(path);
    if (request.smooth) simplifier.smoothBSpline(path);
    simplified.clear();
    for (const ob::State* s : path.getStates()) simplified.push_back(to_vector(s, dof));
  }
  // Re-check at the finer step, exactly (no padding); fall back to the raw path.
  Invalidity why;
  if (path_valid(simplified, im.options.verify_step_rad, &why)) {
    r.waypoints = std::move(simplified);
  } else if (path_valid(raw, im.options.verify_step_rad, &why)) {
    r.waypoints = std::move(raw);
  } else {
    return finish(PlanStatus::no_path, "the planned path failed its re-check at the finer step: " + strict_->describe(why, {}));
  }
  r.trajectory = TimedPath(r.waypoints, im.v_max, im.a_max);
  return finish(PlanStatus::ok, fmt::format("{} waypoints ({} before simplification), {:.3f} s of motion", r.waypoints.size(),
                                            r.raw_waypoints, r.trajectory.duration()));
}

}  // namespace telearm::planning
