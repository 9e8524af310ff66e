// station_planning.cpp — the Station's planning layer (docs/planning.md "In the station"): the
// scene as obstacles, the clearance guard the control loop runs, and the messages that plan
// (`plan`, `execute`, `ik_branches`, `cspace_slice`, the planned mode's tool_pose / joint_target /
// play). Everything here but the guard runs on the planner thread: planning takes milliseconds
// to its time budget and never runs where the control loop or the e-stop waits.
#include "telearm/station/station_planning.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/planning/collision_model.hpp"
#include "telearm/planning/planner.hpp"
#include "telearm/station/station_internal.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

namespace telearm::station {

using nlohmann::json;
using namespace detail;

namespace detail {

std::vector<planning::Obstacle> scene_obstacles(const Scene& scene) {
  std::vector<planning::Obstacle> out;
  for (const SceneItem& it : scene.items()) {
    planning::Obstacle o;
    o.name = it.id;
    switch (it.kind) {
      case SceneItemKind::keep_out_sphere: {
        const auto& s = std::get<motion::KeepOutSphere>(it.fixture);
        o.shape = planning::SphereObstacle{s.center, s.radius};
        break;
      }
      case SceneItemKind::keep_out_box: {
        const auto& b = std::get<motion::KeepOutBox>(it.fixture);
        o.shape = planning::box_between(b.min, b.max);
        break;
      }
      case SceneItemKind::keep_out_cylinder: {
        planning::CylinderObstacle c;
        c.T_base_cylinder = Eigen::Isometry3d::Identity();
        c.T_base_cylinder.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), it.cylinder.axis).toRotationMatrix();
        c.T_base_cylinder.translation() = it.cylinder.center_mm;
        c.radius_mm = it.cylinder.radius_mm;
        c.length_mm = it.cylinder.length_mm;
        o.shape = c;
        break;
      }
      case SceneItemKind::keep_out_mesh: o.shape = planning::MeshObstacle{it.mesh.vertices_mm, it.mesh.triangles}; break;
      case SceneItemKind::keep_in_box:
      case SceneItemKind::plane:
      case SceneItemKind::line:
      case SceneItemKind::object: continue;  // not obstacles
    }
    out.push_back(std::move(o));
  }
  return out;
}

CollisionGuard::CollisionGuard(std::shared_ptr<const planning::CollisionChecker> checker) : checker_(std::move(checker)), ws_(*checker_) {}

double CollisionGuard::clearance_mm(std::span<const double> q) noexcept { return clearance_at(q).distance_mm; }

void CollisionGuard::set_jaw(std::optional<double> jaw_value) noexcept {
  if (jaw_value == jaw_) return;
  jaw_ = jaw_value;
  has_last_ = false;  // the cached answer was for the other jaw
}

const planning::Clearance& CollisionGuard::clearance_at(std::span<const double> q) noexcept {
  const size_t n = std::min(q.size(), last_q_.size());
  if (has_last_ && std::equal(q.begin(), q.begin() + static_cast<std::ptrdiff_t>(n), last_q_.begin())) return last_;
  last_ = checker_->live_distance(q, ws_, jaw_);
  std::copy(q.begin(), q.begin() + static_cast<std::ptrdiff_t>(n), last_q_.begin());
  has_last_ = true;
  return last_;
}

void CollisionGuard::describe(const planning::PairId& pair, std::array<char, 160>& out) const noexcept {
  // snprintf into the snapshot's buffer: the control loop does not allocate.
  const auto& links = checker_->model().links();
  const auto link = [&](int i) { return i >= 0 && i < static_cast<int>(links.size()) ? links[static_cast<size_t>(i)].name.c_str() : "?"; };
  if (!pair.valid()) {
    out[0] = '\0';
  } else if (pair.self()) {
    std::snprintf(out.data(), out.size(), "link '%s' and link '%s'", link(pair.link_a), link(pair.link_b));
  } else {
    const auto& scene = checker_->scene();
    const size_t o = static_cast<size_t>(pair.obstacle);
    if (o < scene.size() && !scene[o].name.empty())
      std::snprintf(out.data(), out.size(), "link '%s' and obstacle '%s'", link(pair.link_a), scene[o].name.c_str());
    else
      std::snprintf(out.data(), out.size(), "link '%s' and obstacle #%d", link(pair.link_a), pair.obstacle);
  }
}

}  // namespace detail

// The last plan: its checked waypoints and the trajectory `execute` runs.
struct Station::PlannedPath {
  std::uint64_t id = 0;
  std::vector<Eigen::VectorXd> waypoints;  // rad, start .. goal
  std::shared_ptr<Plan> plan;
  json summary;  // the reply's "plan"
};

namespace {

constexpr double kStartToleranceRad = 0.5 * kDeg;  // execute: the arm is where the plan starts
constexpr int kMaxPreviewSamples = 600;
constexpr double kPreviewRateHz = 30;

json deg_array(const Eigen::VectorXd& q) {
  json a = json::array();
  for (Eigen::Index i = 0; i < q.size(); ++i) a.push_back(q[i] / kDeg);
  return a;
}

}  // namespace

std::shared_ptr<const planning::CollisionChecker> Station::current_checker() const {
  std::lock_guard lock(scene_mu_);
  return checker_;
}

std::unique_ptr<planning::Planner> Station::make_planner(std::string_view type, planning::PlannerOptions& po) const {
  const std::shared_ptr<const planning::CollisionChecker> scene_checker = current_checker();
  if (!scene_checker)
    throw CommandError(api::ErrorCode::bad_state, fmt::format("{}: this station runs without collision geometry (started with collision off)", type));
  // The planning checker keeps half the stop distance (so a plan never ends where the guard
  // would stop the arm short of it); the planner's own padding comes on top of that.
  planning::CheckerOptions co = scene_checker->options();
  co.padding_mm = options_.limits.clearance_stop_mm / 2;
  auto checker = std::make_shared<const planning::CollisionChecker>(collision_model_, scene_checker->scene(), co);
  playback_limits(model_, options_.limits, po.max_velocity_rad_s, po.max_acceleration_rad_s2);
  return std::make_unique<planning::Planner>(checker, po);
}

namespace {
void require_ok(const planning::PlanResult& r, std::string_view type, std::string_view leg) {
  switch (r.status) {
    case planning::PlanStatus::ok: return;
    case planning::PlanStatus::bad_request: throw std::invalid_argument(fmt::format("{}: {}{}", type, leg, r.message));
    default:
      throw CommandError(api::ErrorCode::no_path, fmt::format("{}: {}{} ({}); nothing moved", type, leg, r.message, planning::to_string(r.status)));
  }
}
}  // namespace

std::shared_ptr<const Station::PlannedPath> Station::store_plan(const std::vector<Eigen::VectorXd>& waypoints, const planning::PlannerOptions& po,
                                                               json summary) {
  const int n = dof_;
  auto path = std::make_shared<PlannedPath>();
  path->waypoints = waypoints;
  path->plan = std::make_shared<Plan>();
  Plan& p = *path->plan;
  p.kind = Plan::Kind::joint;
  p.checked = true;
  p.count = static_cast<int>(waypoints.size());
  double t = 0;
  for (size_t k = 1; k < waypoints.size(); ++k) {
    p.joint_moves.emplace_back(waypoints[k - 1], waypoints[k], po.max_velocity_rad_s, po.max_acceleration_rad_s2, motion::Profile::trapezoidal);
    p.start_s.push_back(t);
    t += p.joint_moves.back().duration();
  }
  if (p.joint_moves.empty()) {  // already at the goal: one standing move
    p.joint_moves.emplace_back(waypoints.front(), waypoints.front(), po.max_velocity_rad_s, po.max_acceleration_rad_s2, motion::Profile::trapezoidal);
    p.start_s.push_back(0);
  }
  p.duration_s = t;

  // The preview: the same trajectory sampled (the ghost runs it) and the tool point along it.
  json wp = json::array(), samples_t = json::array(), samples = json::array(), tool = json::array();
  for (const Eigen::VectorXd& w : waypoints) wp.push_back(deg_array(w));
  const int count = std::clamp(static_cast<int>(std::ceil(t * kPreviewRateHz)) + 1, 2, kMaxPreviewSamples);
  FkWorkspace fk(model_);
  Eigen::VectorXd q(n), qd(n), qdd(n);
  for (int k = 0; k < count; ++k) {
    const double ts = t * k / (count - 1);
    const auto it = std::upper_bound(p.start_s.begin(), p.start_s.end(), ts);
    const size_t seg = static_cast<size_t>(std::max<std::ptrdiff_t>(1, it - p.start_s.begin()) - 1);
    p.joint_moves[seg].sample(ts - p.start_s[seg], q, qd, qdd);
    forward_kinematics(model_, std::span<const double>(q.data(), static_cast<size_t>(n)), fk);
    samples_t.push_back(ts);
    samples.push_back(deg_array(q));
    tool.push_back(vec3(fk.T_base_tool.translation()));
  }
  summary["waypoints_deg"] = std::move(wp);
  summary["duration_s"] = t;
  summary["samples_t_s"] = std::move(samples_t);
  summary["samples_deg"] = std::move(samples);
  summary["tool_path_mm"] = std::move(tool);
  std::lock_guard lock(planned_mu_);
  path->id = ++plan_ids_;
  p.planned_id = path->id;
  summary["id"] = path->id;
  path->summary = std::move(summary);
  planned_ = path;
  return path;
}

json Station::plan_command(const api::PlanPath& c, std::string_view type, std::uint64_t epoch) {
  (void)epoch;  // planning moves nothing: an e-stop while it runs voids only what would move
  planning::PlannerOptions po;
  const std::unique_ptr<planning::Planner> planner = make_planner(type, po);
  const StationSnapshot snap = snapshot();
  const int n = dof_;
  planning::PlanRequest req;
  req.start = Eigen::Map<const Eigen::VectorXd>(snap.q_commanded_rad.data(), n);
  if (c.joints_deg) {
    Eigen::VectorXd goal(n);
    for (int i = 0; i < n; ++i) {
      const double d = (*c.joints_deg)[static_cast<size_t>(i)];
      check_joint_deg(type, static_cast<size_t>(i), d, type == "plan" ? "joints_deg" : "deg");
      goal[i] = d * kDeg;
    }
    req.goal_q = goal;
  } else {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = rotation_from_zyx({c.zyx_deg->x * kDeg, c.zyx_deg->y * kDeg, c.zyx_deg->z * kDeg});
    T.translation() = Eigen::Vector3d(c.position_mm->x, c.position_mm->y, c.position_mm->z);
    req.goal_pose = T;
  }
  req.algorithm = api::to_string(c.algorithm);
  req.time_budget_s = c.time_budget_s;
  req.seed = static_cast<std::uint32_t>(c.seed);
  const planning::PlanResult r = planner->plan(req);
  require_ok(r, type, "");
  const auto path = store_plan(r.waypoints, po,
                               {{"algorithm", r.algorithm},
                                {"planning_time_s", r.planning_time_s},
                                {"solve_time_s", r.solve_time_s},
                                {"checks", r.checks},
                                {"goals_valid", r.goals_valid},
                                {"padding_mm", planner->padding_mm() + options_.limits.clearance_stop_mm / 2}});
  return {{"plan", path->summary}};
}

json Station::execute_command(std::string_view type, std::uint64_t epoch) {
  std::shared_ptr<const PlannedPath> path;
  {
    std::lock_guard lock(planned_mu_);
    path = planned_;
  }
  if (!path) throw std::out_of_range(fmt::format("{}: no plan yet (send plan first)", type));
  const StationSnapshot snap = snapshot();
  // The plan starts where the arm was when it was made; from anywhere else its first segment
  // was never checked.
  for (int i = 0; i < dof_; ++i) {
    const double d = std::abs(snap.q_commanded_rad[static_cast<size_t>(i)] - path->waypoints.front()[i]);
    if (d > kStartToleranceRad)
      throw CommandError(api::ErrorCode::bad_state,
                         fmt::format("{}: the arm moved since plan {} (joint {} is {:.2f} deg from its start); plan again", type, path->id, i, d / kDeg));
  }
  // The scene may have changed since: the path is checked again, at the finer step.
  const std::shared_ptr<const planning::CollisionChecker> checker = current_checker();
  if (!checker) throw CommandError(api::ErrorCode::bad_state, fmt::format("{}: this station runs without collision geometry", type));
  planning::CheckerWorkspace ws(*checker);
  planning::Invalidity why;
  if (!planning::path_valid(*checker, ws, path->waypoints, 0.1 * kDeg, &why))
    throw CommandError(api::ErrorCode::no_path, fmt::format("{}: plan {} now collides ({}): the scene changed; plan again", type, path->id, checker->describe(why, {})));
  Mode mode;
  {
    std::lock_guard lock(inbox_mu_);
    mode = inbox_.mode;
  }
  start_plan(type, path->plan, 1.0, epoch, mode == Mode::planned ? Mode::planned : Mode::trajectory);
  return {{"plan_id", path->id}, {"duration_s", path->plan->duration_s}};
}

void Station::recheck_started_path(const planning::CollisionChecker& checker) {
  std::shared_ptr<const Plan> plan;
  {
    std::lock_guard lock(planned_mu_);
    plan = started_checked_;
  }
  if (!plan || plan->kind != Plan::Kind::joint || plan->joint_moves.empty()) return;
  const StationSnapshot snap = snapshot();
  if (snap.playback == PlaybackState::idle || std::abs(snap.playback_duration_s - plan->duration_s) > 1e-9) return;
  // The path ahead: where the arm is commanded now, then the end of the segment it is on and of
  // every segment after it (joint-space straight lines, as the planner checked them).
  std::vector<Eigen::VectorXd> ahead;
  ahead.emplace_back(Eigen::Map<const Eigen::VectorXd>(snap.q_commanded_rad.data(), dof_));
  const auto it = std::upper_bound(plan->start_s.begin(), plan->start_s.end(), snap.playback_t_s);
  const std::size_t seg = static_cast<std::size_t>(std::max<std::ptrdiff_t>(1, it - plan->start_s.begin()) - 1);
  Eigen::VectorXd q(dof_), qd(dof_), qdd(dof_);
  for (std::size_t j = seg; j < plan->joint_moves.size(); ++j) {
    plan->joint_moves[j].sample(plan->joint_moves[j].duration(), q, qd, qdd);
    ahead.push_back(q);
  }
  planning::CheckerWorkspace ws(checker);
  planning::Invalidity why;
  if (planning::path_valid(checker, ws, ahead, 0.1 * kDeg, &why)) return;
  const std::string text = fmt::format("the scene changed: the planned path ahead collides ({}); stopped where it was: plan again",
                                       checker.describe(why, {}));
  post_stop(text);
}

json Station::ik_branches_command(const api::IkBranches& c) {
  const std::shared_ptr<const planning::CollisionChecker> checker = current_checker();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = rotation_from_zyx({c.zyx_deg.x * kDeg, c.zyx_deg.y * kDeg, c.zyx_deg.z * kDeg});
  T.translation() = Eigen::Vector3d(c.position_mm.x, c.position_mm.y, c.position_mm.z);
  const StationSnapshot snap = snapshot();
  const Eigen::VectorXd start = Eigen::Map<const Eigen::VectorXd>(snap.q_commanded_rad.data(), dof_);
  std::string ik_text;
  const std::vector<Eigen::VectorXd> solutions = planning::ik_candidates(model_, T, start, planning::PlannerOptions{}, &ik_text);
  json branches = json::array();
  std::optional<planning::CheckerWorkspace> ws;
  if (checker) ws.emplace(*checker);
  for (const Eigen::VectorXd& q : solutions) {
    json b = {{"joints_deg", deg_array(q)}};
    if (checker) {
      planning::Invalidity why;
      const bool ok = checker->is_valid(std::span<const double>(q.data(), static_cast<size_t>(q.size())), *ws, &why);
      b["free"] = ok;
      if (!ok) b["why"] = checker->describe(why, std::span<const double>(q.data(), static_cast<size_t>(q.size())));
    } else {
      b["free"] = true;
    }
    branches.push_back(std::move(b));
  }
  return {{"branches", branches}, {"method", servo_->ik_method() == IkMethod::numeric ? "numeric" : "closed_form"}, {"ik", ik_text}};
}

json Station::cspace_slice_command(const api::CspaceSlice& c) {
  const std::shared_ptr<const planning::CollisionChecker> checker = current_checker();
  if (!checker) throw CommandError(api::ErrorCode::bad_state, "cspace_slice: this station runs without collision geometry");
  if (c.joint_x >= dof_ || c.joint_y >= dof_)
    throw std::invalid_argument(fmt::format("cspace_slice: \"joints\": expected joint indices in 0..{}, got [{}, {}]", dof_ - 1, c.joint_x, c.joint_y));
  const StationSnapshot snap = snapshot();
  std::vector<double> q(snap.q_commanded_rad.begin(), snap.q_commanded_rad.begin() + dof_);
  if (c.fixed_deg)
    for (int i = 0; i < dof_; ++i) q[static_cast<size_t>(i)] = (*c.fixed_deg)[static_cast<size_t>(i)] * kDeg;
  const Joint& jx = model_.actuated_joint(c.joint_x);
  const Joint& jy = model_.actuated_joint(c.joint_y);
  const int cells = c.cells;
  std::string blocked(static_cast<size_t>(cells * cells), '0');
  planning::CheckerWorkspace ws(*checker);
  int count = 0;
  for (int r = 0; r < cells; ++r) {
    q[static_cast<size_t>(c.joint_y)] = jy.min + (r + 0.5) * (jy.max - jy.min) / cells;
    for (int k = 0; k < cells; ++k) {
      q[static_cast<size_t>(c.joint_x)] = jx.min + (k + 0.5) * (jx.max - jx.min) / cells;
      if (!checker->is_valid(q, ws)) {
        blocked[static_cast<size_t>(r * cells + k)] = '1';
        ++count;
      }
    }
  }
  json fixed = json::array();
  for (int i = 0; i < dof_; ++i) fixed.push_back(i == c.joint_x || i == c.joint_y ? snap.q_commanded_rad[static_cast<size_t>(i)] / kDeg : q[static_cast<size_t>(i)] / kDeg);
  return {{"joints", json::array({c.joint_x, c.joint_y})},
          {"names", json::array({jx.name, jy.name})},
          {"cells", cells},
          {"lo_deg", json::array({jx.min / kDeg, jy.min / kDeg})},
          {"hi_deg", json::array({jx.max / kDeg, jy.max / kDeg})},
          {"fixed_deg", fixed},
          {"blocked", blocked},
          {"blocked_count", count}};
}

void Station::require_ready_to_plan_motion(std::string_view type) const {
  require_armed(type);
  if (snapshot().playback != PlaybackState::idle)
    throw CommandError(api::ErrorCode::bad_state, fmt::format("{}: a planned path is running; wait for it or stop it first", type));
}

json Station::plan_and_go(const api::Command& c, std::string_view type, std::uint64_t epoch) {
  api::PlanPath req;
  if (const auto* pose = std::get_if<api::ToolPose>(&c)) {
    req.position_mm = pose->position_mm;
    req.zyx_deg = pose->zyx_deg;
  } else if (const auto* target = std::get_if<api::JointTarget>(&c)) {
    req.joints_deg = target->deg;
  } else {
    throw std::logic_error("plan_and_go: expected tool_pose or joint_target");
  }
  require_ready_to_plan_motion(type);
  json reply = plan_command(req, type, epoch);
  execute_command(type, epoch);
  return reply;
}

json Station::plan_waypoints(const api::Play& c, std::string_view type, std::uint64_t epoch) {
  std::vector<Waypoint> list;
  {
    std::lock_guard lock(waypoints_mu_);
    list = waypoints_;
  }
  if (list.empty()) throw CommandError(api::ErrorCode::bad_state, "play: no waypoints (waypoint_add or waypoints_set first)");
  if (c.space && (*c.space == api::Space::task) == list.front().joint)
    throw CommandError(api::ErrorCode::bad_state, "play: \"space\" does not match the waypoints' kind");
  require_ready_to_plan_motion(type);
  planning::PlannerOptions po;
  const std::unique_ptr<planning::Planner> planner = make_planner(type, po);
  const StationSnapshot snap = snapshot();
  // Every leg planned from where the one before ends; all of them, or nothing moves.
  std::vector<Eigen::VectorXd> all = {Eigen::Map<const Eigen::VectorXd>(snap.q_commanded_rad.data(), dof_)};
  double planning_s = 0;
  long long checks = 0;
  for (size_t k = 0; k < list.size(); ++k) {
    planning::PlanRequest req;
    req.start = all.back();
    if (list[k].joint) req.goal_q = Eigen::Map<const Eigen::VectorXd>(list[k].q_rad.data(), dof_);
    else req.goal_pose = list[k].T;
    req.seed = static_cast<std::uint32_t>(k + 1);
    const planning::PlanResult r = planner->plan(req);
    require_ok(r, type, fmt::format("leg {} (to waypoint {}): ", k + 1, k));
    all.insert(all.end(), r.waypoints.begin() + 1, r.waypoints.end());
    planning_s += r.planning_time_s;
    checks += r.checks;
  }
  const auto path = store_plan(all, po, {{"algorithm", "rrt_connect"}, {"planning_time_s", planning_s}, {"checks", checks}, {"legs", list.size()}});
  start_plan(type, path->plan, c.speed, epoch, Mode::planned);
  return {{"plan", path->summary}};
}

}  // namespace telearm::station
