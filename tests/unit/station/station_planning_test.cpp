// The Station's planning layer on the `sim` backend (the firmware's control logic behind a real
// protocol session): the thesis's far-side-of-the-sphere request reached in the planned mode,
// plan / execute and their refusals, ik_branches, cspace_slice, the clearance guard and the
// state's clearance and ellipsoid. Every configuration the station commands or measures is
// checked against an independent checker: FCL alone (own_capsule_code off) on the same
// collision model, with no padding.
#include "telearm/station/station.hpp"
#include "telearm/station/station_planning.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/model/urdf_import.hpp"
#include "telearm/planning/collision_checker.hpp"
#include "telearm/planning/collision_model.hpp"

#include <Eigen/SVD>
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

namespace telearm::station {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
constexpr double kDeg = M_PI / 180;

Eigen::Isometry3d fk_pose(const RobotModel& m, std::initializer_list<double> q_deg) {
  std::vector<double> q;
  for (double d : q_deg) q.push_back(d * kDeg);
  return tool_pose(m, std::span<const double>(q.data(), q.size()));
}

// The Jacobian's position rows by central differences of the tool point: independent of the
// station's geometric Jacobian.
Eigen::MatrixXd numeric_position_jacobian(const RobotModel& m, const std::vector<double>& q) {
  const int n = static_cast<int>(q.size());
  Eigen::MatrixXd J(3, n);
  for (int i = 0; i < n; ++i) {
    std::vector<double> a = q, b = q;
    a[static_cast<size_t>(i)] += 1e-6;
    b[static_cast<size_t>(i)] -= 1e-6;
    J.col(i) = (tool_pose(m, std::span<const double>(a.data(), a.size())).translation() - tool_pose(m, std::span<const double>(b.data(), b.size())).translation()) / 2e-6;
  }
  return J;
}

json pose_fields(const Eigen::Isometry3d& T) {
  const ZyxAngles a = zyx_from_rotation(T.linear());
  return {{"position_mm", {T.translation().x(), T.translation().y(), T.translation().z()}},
          {"zyx_deg", {a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg}}};
}

class StationPlanning : public ::testing::Test {
 protected:
  const RobotModel model = thesis_5dof_model();
  // The thesis's obstacle case: a keep-out sphere (r = 50 mm) between two tool poses.
  const Eigen::Vector3d centre = fk_pose(model, {0, 40, 60, 40, 0}).translation();
  const Eigen::Isometry3d near_pose = fk_pose(model, {-40, 40, 60, 40, 0}), far_pose = fk_pose(model, {40, 40, 60, 40, 0});

  void SetUp() override {
    StationOptions o;
    station = std::make_unique<Station>(model, Calibration::thesis_default(model), make_backend("sim", {}), o);
    station->start(5s);
    ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 3s));
  }
  void TearDown() override {
    if (station) station->stop();
  }

  json send(const json& m) { return station->handle(m); }
  json ok(const json& m) {
    const json r = send(m);
    EXPECT_TRUE(r.value("ok", false)) << m.dump() << " -> " << r.dump();
    return r;
  }
  void arm_at_start() {
    ok({{"type", "arm"}});
    move_to({-40, 40, 60, 40, 0});
  }
  // A joint target, then wait until the command is there (the loop may not have taken the input
  // yet when the reply comes) and the arm has followed.
  void move_to(const std::vector<double>& deg) {
    ok({{"type", "joint_target"}, {"deg", deg}});
    ASSERT_TRUE(station->wait_for(
        [&](const StationSnapshot& x) {
          for (size_t i = 0; i < deg.size(); ++i)
            if (std::abs(x.q_commanded_rad[i] / kDeg - deg[i]) > 0.01) return false;
          return true;
        },
        15s))
        << motion::to_string(station->snapshot().step);
    ASSERT_TRUE(settled(10s)) << motion::to_string(station->snapshot().step);
  }
  void add_sphere() {
    ok({{"type", "scene_add"}, {"item", {{"id", "ball"}, {"kind", "keep_out_sphere"}, {"center_mm", {centre.x(), centre.y(), centre.z()}}, {"radius_mm", 50}}}});
  }
  bool settled(std::chrono::milliseconds timeout) {
    return station->wait_for(
        [](const StationSnapshot& x) {
          if (!x.measured_valid || x.state == StationState::moving || x.playback != PlaybackState::idle) return false;
          for (int i = 0; i < x.dof; ++i)
            if (std::abs(x.q_measured_rad[static_cast<size_t>(i)] - x.q_commanded_rad[static_cast<size_t>(i)]) > 1 * kDeg) return false;
          return true;
        },
        timeout);
  }
  // The independent checker: the station's collision model (the engine's capsules for this DH
  // arm), the scene's sphere, FCL for every pair.
  planning::CollisionChecker independent(std::vector<planning::Obstacle> scene) const {
    planning::CheckerOptions co;
    co.own_capsule_code = false;
    return planning::CollisionChecker(planning::CollisionModel::build(station->model()), std::move(scene), co);
  }
  std::vector<planning::Obstacle> sphere_scene() const { return {{"ball", planning::SphereObstacle{centre, 50}}}; }

  // Watches every snapshot until `done` (or the deadline): each commanded and measured
  // configuration must be free for `checker`. Returns the number of snapshots checked.
  int watch_free(const planning::CollisionChecker& checker, const std::function<bool(const StationSnapshot&)>& done,
                 std::chrono::milliseconds timeout, double* min_clearance_mm = nullptr) {
    planning::CheckerWorkspace ws(checker);
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    std::uint64_t seen = 0;
    int checked = 0;
    while (std::chrono::steady_clock::now() < deadline) {
      station->wait_for([&](const StationSnapshot& x) { return x.seq > seen; }, 200ms);
      const StationSnapshot s = station->snapshot();
      if (s.seq == seen) continue;
      seen = s.seq;
      for (const auto* q : {&s.q_commanded_rad, &s.q_measured_rad}) {
        const std::span<const double> qs(q->data(), static_cast<size_t>(s.dof));
        planning::Invalidity why;
        EXPECT_TRUE(checker.is_valid(qs, ws, &why)) << (q == &s.q_commanded_rad ? "commanded " : "measured ") << checker.describe(why, qs);
        if (min_clearance_mm) *min_clearance_mm = std::min(*min_clearance_mm, checker.distance(qs, ws).distance_mm);
      }
      ++checked;
      if (done(s)) return checked;
    }
    ADD_FAILURE() << "not done within the deadline";
    return checked;
  }
  // A done condition for watch_free: the playback was seen running and is over, at rest (the
  // reply to play / execute comes before the loop has taken the path).
  static std::function<bool(const StationSnapshot&)> playback_over() {
    auto seen = std::make_shared<bool>(false);
    return [seen](const StationSnapshot& s) {
      *seen = *seen || s.playback == PlaybackState::playing;
      return *seen && s.playback == PlaybackState::idle && s.state == StationState::hold;
    };
  }
  double distance_to(const StationSnapshot& s, const Eigen::Isometry3d& T) const {
    return (Eigen::Vector3d(s.T_base_tool_commanded.m[3], s.T_base_tool_commanded.m[7], s.T_base_tool_commanded.m[11]) - T.translation()).norm();
  }

  std::unique_ptr<Station> station;
};

TEST_F(StationPlanning, FarSideOfTheSphereIsReachedInThePlannedModeAndNothingEntersIt) {
  arm_at_start();
  add_sphere();
  // The defect the issue starts from: outside the planned mode the tool stops at the sphere.
  ok({{"type", "mode"}, {"mode", "restricted"}});
  json pose = pose_fields(far_pose);
  pose["type"] = "tool_pose";
  ok(pose);
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::hold; }, 10s));
  std::this_thread::sleep_for(300ms);  // let it come to rest where it stops
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::hold; }, 10s));
  EXPECT_GT(distance_to(station->snapshot(), far_pose), 20) << "restricted: it stays short of the far pose (else the case is void)";

  // Back to the start, then the planned mode: the same request goes around.
  ok({{"type", "mode"}, {"mode", "direct"}});
  move_to({-40, 40, 60, 40, 0});
  ok({{"type", "mode"}, {"mode", "planned"}});
  const json r = ok(pose);
  ASSERT_TRUE(r.contains("plan")) << r.dump();
  EXPECT_GE(r["plan"]["waypoints_deg"].size(), 3u) << "a detour has a corner";
  const planning::CollisionChecker checker = independent(sphere_scene());
  double min_clearance = INFINITY;
  const int checked = watch_free(
      checker, [&](const StationSnapshot& s) { return s.playback == PlaybackState::idle && s.state == StationState::hold && distance_to(s, far_pose) < 1; },
      20s, &min_clearance);
  EXPECT_GT(checked, 50);
  EXPECT_GT(min_clearance, 0);
  ASSERT_TRUE(settled(5s));
  const StationSnapshot s = station->snapshot();
  EXPECT_LT(distance_to(s, far_pose), 1) << "the far pose reached";
  EXPECT_EQ(s.mode, Mode::planned);
  std::cout << "far side: " << checked << " states checked, closest approach " << min_clearance << " mm, plan of "
            << r["plan"]["waypoints_deg"].size() << " waypoints in " << r["plan"]["planning_time_s"].get<double>() * 1e3 << " ms\n";
}

TEST_F(StationPlanning, WaypointPlaybackInThePlannedModeGoesAroundTheSphere) {
  arm_at_start();
  add_sphere();
  // Out to the far side and back: both legs cross the sphere's plane, both are planned.
  ok({{"type", "waypoints_set"}, {"waypoints", {{{"deg", {40, 40, 60, 40, 0}}}, {{"deg", {-40, 40, 60, 40, 0}}}}}});
  ok({{"type", "mode"}, {"mode", "planned"}});
  const json r = ok({{"type", "play"}});
  ASSERT_TRUE(r.contains("plan")) << r.dump();
  EXPECT_EQ(r["plan"]["legs"], 2);
  // The far waypoint is on the path.
  bool via_far = false;
  for (const json& w : r["plan"]["waypoints_deg"]) via_far |= std::abs(w[0].get<double>() - 40) < 1e-6;
  EXPECT_TRUE(via_far) << r["plan"].dump();
  const planning::CollisionChecker checker = independent(sphere_scene());
  watch_free(checker, playback_over(), 30s);
  ASSERT_TRUE(settled(5s));
  EXPECT_LT(distance_to(station->snapshot(), near_pose), 1) << "back at the first pose";
  // With a waypoint inside the sphere nothing moves.
  ok({{"type", "waypoints_set"}, {"waypoints", {{{"deg", {0, 40, 60, 40, 0}}}}}});
  const StationSnapshot before = station->snapshot();
  const json bad = send({{"type", "play"}});
  EXPECT_EQ(bad.value("code", ""), "no_path") << bad.dump();
  EXPECT_NE(bad.value("error", "").find("leg 1"), std::string::npos) << bad.dump();
  EXPECT_EQ(station->snapshot().q_commanded_rad, before.q_commanded_rad);
}

TEST_F(StationPlanning, AnEstopDuringAPlannedPathStopsItAndNothingResumesIt) {
  arm_at_start();
  add_sphere();
  ok({{"type", "plan"}, {"joints_deg", {40, 40, 60, 40, 0}}});
  ok({{"type", "execute"}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.playback == PlaybackState::playing && x.playback_t_s > 0.3; }, 10s));
  ok({{"type", "estop"}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::estop && x.playback == PlaybackState::idle; }, 1s));
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.backend.device == DeviceStatus::estop && !x.backend.outputs_on; }, 1s));
  const StationSnapshot stopped = station->snapshot();
  std::this_thread::sleep_for(300ms);
  EXPECT_EQ(station->snapshot().q_commanded_rad, stopped.q_commanded_rad) << "the command moved after the e-stop";
  // Reset and arm: the path does not resume, and execute refuses (the arm is not at its start).
  ok({{"type", "reset"}});
  ok({{"type", "arm"}});
  std::this_thread::sleep_for(300ms);
  const StationSnapshot rearmed = station->snapshot();
  EXPECT_EQ(rearmed.playback, PlaybackState::idle);
  EXPECT_NE(rearmed.state, StationState::moving);
  const json e = send({{"type", "execute"}});
  EXPECT_EQ(e.value("code", ""), "bad_state") << e.dump();
  // In the planned mode a target sent while e-stopped is refused and plans nothing.
  ok({{"type", "estop"}});
  ok({{"type", "mode"}, {"mode", "planned"}});
  const json r = send({{"type", "joint_target"}, {"deg", {40, 40, 60, 40, 0}}});
  EXPECT_EQ(r.value("code", ""), "bad_state") << r.dump();
  EXPECT_EQ(station->snapshot().playback, PlaybackState::idle);
}

TEST_F(StationPlanning, PlanMovesNothingAndExecuteRunsItCheckedAgainstTheScene) {
  arm_at_start();
  add_sphere();
  const StationSnapshot before = station->snapshot();
  const json r = ok({{"type", "plan"}, {"joints_deg", {40, 40, 60, 40, 0}}, {"seed", 3}});
  const json& plan = r["plan"];
  ASSERT_GE(plan["samples_deg"].size(), 2u);
  EXPECT_EQ(plan["samples_deg"].size(), plan["samples_t_s"].size());
  EXPECT_EQ(plan["samples_deg"].size(), plan["tool_path_mm"].size());
  // The preview's tool path is the FK of its samples.
  for (size_t k = 0; k < plan["samples_deg"].size(); k += 17) {
    std::vector<double> q;
    for (double d : plan["samples_deg"][k]) q.push_back(d * kDeg);
    const Eigen::Vector3d p = tool_pose(model, std::span<const double>(q.data(), q.size())).translation();
    EXPECT_NEAR((p - Eigen::Vector3d(plan["tool_path_mm"][k][0], plan["tool_path_mm"][k][1], plan["tool_path_mm"][k][2])).norm(), 0, 1e-6);
  }
  std::this_thread::sleep_for(200ms);
  const StationSnapshot after = station->snapshot();
  for (int i = 0; i < 5; ++i) EXPECT_EQ(after.q_commanded_rad[static_cast<size_t>(i)], before.q_commanded_rad[static_cast<size_t>(i)]) << "plan moved joint " << i;

  // The scene changes so that the path collides: execute refuses, nothing moves.
  std::vector<double> mid;
  for (double d : plan["samples_deg"][plan["samples_deg"].size() / 2]) mid.push_back(d * kDeg);
  const Eigen::Vector3d on_path = tool_pose(model, std::span<const double>(mid.data(), mid.size())).translation();
  ok({{"type", "scene_add"}, {"item", {{"id", "late"}, {"kind", "keep_out_sphere"}, {"center_mm", {on_path.x(), on_path.y(), on_path.z()}}, {"radius_mm", 20}}}});
  json e = send({{"type", "execute"}});
  EXPECT_EQ(e.value("code", ""), "no_path") << e.dump();
  EXPECT_NE(e.value("error", "").find("late"), std::string::npos) << e.dump();
  EXPECT_EQ(station->snapshot().playback, PlaybackState::idle);
  ok({{"type", "scene_remove"}, {"item_id", "late"}});

  // Executed: the arm ends at the plan's last waypoint, every state free.
  e = ok({{"type", "execute"}});
  EXPECT_EQ(e["plan_id"], plan["id"]);
  const planning::CollisionChecker checker = independent(sphere_scene());
  watch_free(checker, playback_over(), 20s);
  ASSERT_TRUE(settled(5s));
  const StationSnapshot end = station->snapshot();
  const json& last = plan["waypoints_deg"].back();
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(end.q_commanded_rad[static_cast<size_t>(i)] / kDeg, last[static_cast<size_t>(i)].get<double>(), 0.05) << i;

  // The arm is no longer where the plan started: execute again is refused.
  e = send({{"type", "execute"}});
  EXPECT_EQ(e.value("code", ""), "bad_state") << e.dump();
}

// An obstacle put across the path ahead while it plays: the station checks the rest of the path
// against the new scene at once and stops the playback there (decelerating where the arm is, far
// from the obstacle), saying why; it does not drive on until the guard stops it at contact
// distance. A scene edit that leaves the path ahead free changes nothing.
TEST_F(StationPlanning, AnObstaclePutAcrossThePathAheadStopsThePlaybackAtOnceSayingWhy) {
  arm_at_start();
  add_sphere();
  const json r = ok({{"type", "plan"}, {"joints_deg", {40, 40, 60, 40, 0}}, {"seed", 3}});
  const json& samples = r["plan"]["samples_deg"];
  ASSERT_GE(samples.size(), 10u);
  auto tool_at = [&](std::size_t k) -> Eigen::Vector3d {
    std::vector<double> q;
    for (double d : samples[k]) q.push_back(d * kDeg);
    return tool_pose(model, std::span<const double>(q.data(), q.size())).translation();
  };
  ok({{"type", "execute"}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.playback == PlaybackState::playing && x.playback_t_s > 0.1; }, 5s));
  // A keep-out box far from the path: nothing changes.
  ok({{"type", "scene_add"}, {"item", {{"id", "aside"}, {"kind", "keep_out_sphere"}, {"center_mm", {0, 0, -400}}, {"radius_mm", 30}}}});
  EXPECT_FALSE(station->wait_for([](const StationSnapshot& x) { return x.playback == PlaybackState::idle; }, 100ms))
      << station->snapshot().playback_reason.data();
  const StationSnapshot at_edit = station->snapshot();
  ASSERT_EQ(at_edit.playback, PlaybackState::playing);
  // A 20 mm sphere where the tool will be late on the path, chosen clear of the arm as it is now
  // (by 30 mm: the arm moves on a little while the edit is made).
  // (A sphere 30 mm larger is free of the arm there.)
  Eigen::Vector3d late = Eigen::Vector3d::Zero();
  bool found = false;
  for (std::size_t k = samples.size() * 95 / 100; k > samples.size() * 4 / 10 && !found; --k) {
    const planning::CollisionChecker probe = independent({{"late", planning::SphereObstacle{tool_at(k), 50}}});
    planning::CheckerWorkspace pws(probe);
    found = probe.is_valid(std::span<const double>(at_edit.q_commanded_rad.data(), 5), pws);
    if (found) late = tool_at(k);
  }
  ASSERT_TRUE(found) << "no place on the path ahead clear of the arm";
  ok({{"type", "scene_add"}, {"item", {{"id", "late"}, {"kind", "keep_out_sphere"}, {"center_mm", {late.x(), late.y(), late.z()}}, {"radius_mm", 20}}}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.playback == PlaybackState::idle; }, 2s));
  const StationSnapshot stopped = station->snapshot();
  const std::string why = stopped.playback_reason.data();
  EXPECT_NE(why.find("the scene changed: the planned path ahead collides"), std::string::npos) << why;
  EXPECT_NE(why.find("'late'"), std::string::npos) << why;
  EXPECT_EQ(Station::state_to_json(stopped, station->model())["trajectory"].value("reason", ""), why);
  EXPECT_LT(stopped.playback_t_s, stopped.playback_duration_s * 0.8);
  ASSERT_TRUE(settled(5s));
  // Where it came to rest: free, and well clear of the new sphere (the guard alone would have
  // let it come to 2 mm).
  const planning::CollisionChecker checker = independent({{"ball", planning::SphereObstacle{centre, 50}}, {"late", planning::SphereObstacle{late, 20}}});
  planning::CheckerWorkspace ws(checker);
  const StationSnapshot rest = station->snapshot();
  const std::span<const double> q(rest.q_commanded_rad.data(), 5);
  planning::Invalidity inv;
  EXPECT_TRUE(checker.is_valid(q, ws, &inv)) << checker.describe(inv, q) << " stopped at t=" << stopped.playback_t_s << " of " << stopped.playback_duration_s
      << ", edit at t=" << at_edit.playback_t_s;
  EXPECT_GT(checker.distance(q, ws).distance_mm, 10.0);
  // Nothing resumes it; a new start clears the reason.
  EXPECT_FALSE(station->wait_for([](const StationSnapshot& x) { return x.playback != PlaybackState::idle; }, 300ms));
}

TEST_F(StationPlanning, ImpossibleGoalsAreNoPathAndMoveNothing) {
  arm_at_start();
  add_sphere();
  const StationSnapshot before = station->snapshot();
  // A tool pose inside the sphere: no collision-free IK solution.
  json inside = pose_fields(fk_pose(model, {0, 40, 60, 40, 0}));
  inside["type"] = "plan";
  json r = send(inside);
  EXPECT_EQ(r.value("code", ""), "no_path") << r.dump();
  EXPECT_NE(r.value("error", "").find("ball"), std::string::npos) << r.dump();
  // (Self-collision goals: the thesis arm's calibrated ranges leave none; the planning library's
  // tests refuse them on wider limits, tests/unit/planning.)
  const StationSnapshot after = station->snapshot();
  for (int i = 0; i < 5; ++i) EXPECT_EQ(after.q_commanded_rad[static_cast<size_t>(i)], before.q_commanded_rad[static_cast<size_t>(i)]);
  EXPECT_EQ(after.playback, PlaybackState::idle);
  // In the planned mode a tool pose that cannot be reached moves nothing either.
  ok({{"type", "mode"}, {"mode", "planned"}});
  inside["type"] = "tool_pose";
  r = send(inside);
  EXPECT_EQ(r.value("code", ""), "no_path") << r.dump();
  EXPECT_EQ(station->snapshot().playback, PlaybackState::idle);
}

TEST(StationPlanningBudget, AnEnclosedGoalIsNoPathWithinTheBudget) {
  // The joints narrowed to a thin tube (+-2 deg) around one shape, the base free over +-60 deg:
  // every way from base -40 to +40 deg passes base 0, where the sphere sits on the tool. The
  // goal is valid but enclosed (tests/unit/planning's EnclosedGoal case, through the station).
  Eigen::VectorXd centre(5);
  centre << 0, 40, 60, 40, 0;
  centre *= kDeg;
  Eigen::VectorXd lo = centre.array() - 2 * kDeg, hi = centre.array() + 2 * kDeg;
  lo[0] = -60 * kDeg;
  hi[0] = 60 * kDeg;
  const RobotModel model = thesis_5dof_model().with_narrowed_limits(lo, hi);
  const Eigen::Vector3d p = tool_pose(model, std::span<const double>(centre.data(), 5)).translation();
  Station st(model, Calibration::thesis_default(thesis_5dof_model()), make_backend("sim", {}), StationOptions{});
  st.start(5s);
  ASSERT_TRUE(st.wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 3s));
  EXPECT_TRUE(st.handle({{"type", "arm"}}).value("ok", false));
  EXPECT_TRUE(st.handle({{"type", "joint_target"}, {"deg", {-40, 40, 60, 40, 0}}}).value("ok", false));
  ASSERT_TRUE(st.wait_for([](const StationSnapshot& x) { return std::abs(x.q_commanded_rad[0] + 40 * kDeg) < 1e-6 && x.state == StationState::hold; }, 10s));
  EXPECT_TRUE(st.handle({{"type", "scene_add"}, {"item", {{"id", "ball"}, {"kind", "keep_out_sphere"}, {"center_mm", {p.x(), p.y(), p.z()}}, {"radius_mm", 50}}}}).value("ok", false));
  const StationSnapshot before = st.snapshot();
  const auto t0 = std::chrono::steady_clock::now();
  const json r = st.handle({{"type", "plan"}, {"joints_deg", {40, 40, 60, 40, 0}}, {"time_budget_s", 0.3}});
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(r.value("code", ""), "no_path") << r.dump();
  EXPECT_NE(r.value("error", "").find("no path found within 0.300 s"), std::string::npos) << r.dump();
  EXPECT_GE(took, 0.3 * 0.95);
  EXPECT_LT(took, 0.3 + 1.0) << "the budget plus slack for a busy machine";
  const StationSnapshot after = st.snapshot();
  for (int i = 0; i < 5; ++i) EXPECT_EQ(after.q_commanded_rad[static_cast<size_t>(i)], before.q_commanded_rad[static_cast<size_t>(i)]);
  st.stop();
}

TEST_F(StationPlanning, IkBranchesAreEverySolutionOfThePoseEachChecked) {
  add_sphere();
  const planning::CollisionChecker checker = independent(sphere_scene());
  planning::CheckerWorkspace ws(checker);
  // Poses from configurations inside the station's ranges (a seeded grid): each pose's branches
  // must include the configuration it came from, and every branch must be a solution.
  const RobotModel& m = station->model();
  int poses = 0, most = 0;
  for (double q2 = 40; q2 <= 140; q2 += 50)
    for (double q3 = -20; q3 <= 120; q3 += 35)
      for (double q4 = -60; q4 <= 60; q4 += 60) {
        const std::vector<double> q0 = {20 * kDeg, q2 * kDeg, q3 * kDeg, q4 * kDeg, 10 * kDeg};
        bool in_range = true;
        for (int i = 0; i < 5; ++i) in_range &= q0[static_cast<size_t>(i)] > m.actuated_joint(i).min && q0[static_cast<size_t>(i)] < m.actuated_joint(i).max;
        if (!in_range) continue;
        ++poses;
        const Eigen::Isometry3d pose = tool_pose(model, std::span<const double>(q0.data(), 5));
        json msg = pose_fields(pose);
        msg["type"] = "ik_branches";
        const json r = ok(msg);
        EXPECT_EQ(r["method"], "closed_form");
        most = std::max(most, static_cast<int>(r["branches"].size()));
        bool found_q0 = false;
        for (const json& b : r["branches"]) {
          std::vector<double> q;
          for (double d : b["joints_deg"]) q.push_back(d * kDeg);
          const Eigen::Isometry3d T = tool_pose(model, std::span<const double>(q.data(), q.size()));
          EXPECT_LT((T.translation() - pose.translation()).norm(), 1e-3) << b.dump();
          EXPECT_GT(T.linear().col(2).dot(pose.linear().col(2)), 1 - 1e-6) << b.dump();
          EXPECT_EQ(b["free"].get<bool>(), checker.is_valid(std::span<const double>(q.data(), q.size()), ws)) << b.dump();
          double d = 0;
          for (size_t i = 0; i < 5; ++i) d = std::max(d, std::abs(q[i] - q0[i]));
          found_q0 |= d < 1e-4;
        }
        EXPECT_TRUE(found_q0) << "the configuration the pose came from is one of its branches: " << r.dump();
      }
  EXPECT_GT(poses, 5);
  EXPECT_GE(most, 2) << "some pose has several branches (elbow up and down)";
}

TEST_F(StationPlanning, IkBranchesOfTheFarPoseIncludeAFreeOne) {
  add_sphere();
  json m = pose_fields(far_pose);
  m["type"] = "ik_branches";
  const json r = ok(m);
  ASSERT_GE(r["branches"].size(), 1u) << r.dump();
  const planning::CollisionChecker checker = independent(sphere_scene());
  planning::CheckerWorkspace ws(checker);
  int free = 0;
  for (const json& b : r["branches"]) {
    std::vector<double> q;
    for (double d : b["joints_deg"]) q.push_back(d * kDeg);
    // Every branch is a solution of the pose (the tool point and, five joints, its approach axis).
    const Eigen::Isometry3d T = tool_pose(model, std::span<const double>(q.data(), q.size()));
    EXPECT_LT((T.translation() - far_pose.translation()).norm(), 1e-3) << b.dump();
    EXPECT_GT(T.linear().col(2).dot(far_pose.linear().col(2)), 1 - 1e-6) << b.dump();
    EXPECT_EQ(b["free"].get<bool>(), checker.is_valid(std::span<const double>(q.data(), q.size()), ws)) << b.dump();
    free += b["free"].get<bool>();
  }
  EXPECT_GE(free, 1);
}

TEST_F(StationPlanning, CspaceSliceCellsAgreeWithAnIndependentChecker) {
  arm_at_start();
  add_sphere();
  const json r = ok({{"type", "cspace_slice"}, {"joints", {0, 1}}, {"cells", 32}});
  const std::string blocked = r["blocked"];
  ASSERT_EQ(blocked.size(), 32u * 32u);
  EXPECT_EQ(r["blocked_count"].get<int>(), static_cast<int>(std::count(blocked.begin(), blocked.end(), '1')));
  EXPECT_GT(r["blocked_count"].get<int>(), 0) << "the sphere blocks part of the q1/q2 plane";
  EXPECT_LT(r["blocked_count"].get<int>(), 32 * 32);
  const planning::CollisionChecker checker = independent(sphere_scene());
  planning::CheckerWorkspace ws(checker);
  std::vector<double> q;
  for (double d : r["fixed_deg"]) q.push_back(d * kDeg);
  const double lo0 = r["lo_deg"][0].get<double>() * kDeg, hi0 = r["hi_deg"][0].get<double>() * kDeg;
  const double lo1 = r["lo_deg"][1].get<double>() * kDeg, hi1 = r["hi_deg"][1].get<double>() * kDeg;
  for (int row = 0; row < 32; ++row)
    for (int col = 0; col < 32; ++col) {
      q[0] = lo0 + (col + 0.5) * (hi0 - lo0) / 32;
      q[1] = lo1 + (row + 0.5) * (hi1 - lo1) / 32;
      EXPECT_EQ(blocked[static_cast<size_t>(row * 32 + col)] == '1', !checker.is_valid(q, ws)) << row << "," << col;
    }
  // Bad joints are refused naming the field.
  json bad = send({{"type", "cspace_slice"}, {"joints", {0, 9}}});
  EXPECT_EQ(bad.value("code", ""), "bad_message");
  EXPECT_NE(bad.value("error", "").find("\"joints\""), std::string::npos) << bad.dump();
  bad = send({{"type", "cspace_slice"}, {"joints", {2, 2}}});
  EXPECT_EQ(bad.value("code", ""), "bad_message") << bad.dump();
}

TEST_F(StationPlanning, JoggingIntoTheSphereSlowsAndStopsBeforeContact) {
  arm_at_start();
  add_sphere();
  // Jog the base joint toward the sphere and hold the jog (re-sent inside the stale window).
  const planning::CollisionChecker checker = independent(sphere_scene());
  planning::CheckerWorkspace ws(checker);
  double min_clearance = INFINITY;
  bool slowed = false, blocked = false;
  const auto deadline = std::chrono::steady_clock::now() + 15s;
  while (std::chrono::steady_clock::now() < deadline && !blocked) {
    ok({{"type", "joint_jog"}, {"deg_s", {20, 0, 0, 0, 0}}});
    std::this_thread::sleep_for(30ms);
    const StationSnapshot s = station->snapshot();
    min_clearance = std::min(min_clearance, checker.distance(std::span<const double>(s.q_commanded_rad.data(), 5), ws).distance_mm);
    slowed |= s.step == motion::StepStatus::clearance_slowed;
    blocked |= s.step == motion::StepStatus::blocked_by_collision;
    // The state's clearance is the same distance, measured by the station's own code.
    if (std::isfinite(s.clearance_mm)) {
      EXPECT_NEAR(s.clearance_mm, checker.distance(std::span<const double>(s.q_commanded_rad.data(), 5), ws).distance_mm, 1e-6);
    }
  }
  EXPECT_TRUE(slowed) << "slowed inside the margin";
  EXPECT_TRUE(blocked) << "stopped before contact";
  EXPECT_GE(min_clearance, 2 - 1e-6) << "never closer than the stop distance";
  EXPECT_LT(min_clearance, 4) << "it came close to the stop distance";
  const StationSnapshot s = station->snapshot();
  EXPECT_NE(std::string(s.clearance_between.data()).find("obstacle 'ball'"), std::string::npos) << s.clearance_between.data();
  // Away from it: full speed again (not slowed, not blocked).
  for (int k = 0; k < 10; ++k) {
    ok({{"type", "joint_jog"}, {"deg_s", {-20, 0, 0, 0, 0}}});
    std::this_thread::sleep_for(30ms);
  }
  const StationSnapshot away = station->snapshot();
  EXPECT_EQ(away.step, motion::StepStatus::moving) << motion::to_string(away.step);
  EXPECT_GT(away.clearance_mm, s.clearance_mm + 2);
}

TEST_F(StationPlanning, TheStatesEllipsoidIsTheJacobiansSingularValues) {
  arm_at_start();
  const json st = station->state();
  ASSERT_TRUE(st["ellipsoid"].is_object()) << st.dump();
  // The Jacobian's position rows by central differences of the tool point (independent of the
  // station's geometric Jacobian), then their SVD.
  std::vector<double> q;
  for (double d : st["q_commanded_deg"]) q.push_back(d * kDeg);
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(numeric_position_jacobian(model, q), Eigen::ComputeFullU);
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(st["ellipsoid"]["radii_mm_s"][static_cast<size_t>(k)].get<double>(), svd.singularValues()[k], 1e-3 * svd.singularValues()[0]) << k;
    const Eigen::Vector3d axis(st["ellipsoid"]["axes"][static_cast<size_t>(k)][0], st["ellipsoid"]["axes"][static_cast<size_t>(k)][1],
                               st["ellipsoid"]["axes"][static_cast<size_t>(k)][2]);
    EXPECT_NEAR(std::abs(axis.dot(svd.matrixU().col(k))), 1, 1e-4) << k;
  }
  // Near a singularity one radius shrinks: the configuration with the smallest third singular
  // value on a grid over the elbow and the wrist (inside the ranges), commanded and compared.
  const RobotModel& m = station->model();
  const auto numeric_svd = [&](const std::vector<double>& qv) {
    return Eigen::JacobiSVD<Eigen::MatrixXd>(numeric_position_jacobian(model, qv)).singularValues();
  };
  std::vector<double> flattest;
  double smallest = INFINITY;
  for (double q3 = m.actuated_joint(2).min + 3 * kDeg; q3 < m.actuated_joint(2).max - 3 * kDeg; q3 += 2 * kDeg)
    for (double q4 = m.actuated_joint(3).min + 3 * kDeg; q4 < m.actuated_joint(3).max - 3 * kDeg; q4 += 2 * kDeg) {
      const std::vector<double> qv = {0, 90 * kDeg, q3, q4, 0};
      const double s3 = numeric_svd(qv)[2];
      if (s3 < smallest) {
        smallest = s3;
        flattest = qv;
      }
    }
  ASSERT_LT(smallest, 0.1 * svd.singularValues()[2]) << "no near-singular configuration in range (the case is void)";
  std::vector<double> target;
  for (double v : flattest) target.push_back(v / kDeg);
  move_to(target);
  const json flat = station->state();
  std::vector<double> qf;
  for (double d : flat["q_commanded_deg"]) qf.push_back(d * kDeg);
  const Eigen::VectorXd sf = numeric_svd(qf);
  EXPECT_NEAR(flat["ellipsoid"]["radii_mm_s"][2].get<double>(), sf[2], 1e-3 * sf[0]);
  EXPECT_LT(flat["ellipsoid"]["radii_mm_s"][2].get<double>(), 0.1 * st["ellipsoid"]["radii_mm_s"][2].get<double>()) << flat["ellipsoid"].dump();
}

TEST_F(StationPlanning, MeshAndCylinderObstaclesAreAvoided) {
  arm_at_start();
  // The same obstacle as a triangle mesh (a box's 12 triangles) and a cylinder beside it.
  const planning::BoxObstacle box = planning::box_between(centre - Eigen::Vector3d(35, 35, 35), centre + Eigen::Vector3d(35, 35, 35));
  const planning::MeshObstacle mesh = planning::box_as_mesh(box);
  json vertices = json::array(), triangles = json::array();
  for (const Eigen::Vector3d& v : mesh.vertices_mm) vertices.push_back({v.x(), v.y(), v.z()});
  for (const auto& t : mesh.triangles) triangles.push_back({t[0], t[1], t[2]});
  ok({{"type", "scene_add"}, {"item", {{"id", "crate"}, {"kind", "keep_out_mesh"}, {"vertices_mm", vertices}, {"triangles", triangles}}}});
  ok({{"type", "scene_add"}, {"item", {{"id", "post"}, {"kind", "keep_out_cylinder"}, {"center_mm", {centre.x() + 60, centre.y(), 0}}, {"radius_mm", 12}, {"length_mm", 300}}}});
  ok({{"type", "mode"}, {"mode", "planned"}});
  ok({{"type", "joint_target"}, {"deg", {40, 40, 60, 40, 0}}});
  planning::CylinderObstacle post;
  post.T_base_cylinder.translation() = Eigen::Vector3d(centre.x() + 60, centre.y(), 0);
  post.radius_mm = 12;
  post.length_mm = 300;
  // The independent check takes the crate as its box (a closed surface's inside is solid there).
  const planning::CollisionChecker checker = independent({{"crate", box}, {"post", post}});
  watch_free(checker, playback_over(), 20s);
  ASSERT_TRUE(settled(5s));
  EXPECT_NEAR(station->snapshot().q_commanded_rad[0] / kDeg, 40, 0.05);
  // Scene limits: a mesh item with an index outside its vertices is refused naming it.
  json bad = send({{"type", "scene_add"}, {"item", {{"kind", "keep_out_mesh"}, {"vertices_mm", {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}}, {"triangles", {{0, 1, 3}}}}}});
  EXPECT_EQ(bad.value("code", ""), "bad_message");
  EXPECT_NE(bad.value("error", "").find("\"triangles\"[0]"), std::string::npos) << bad.dump();
}


// The guard measures the jaw the station commands (set_jaw with GripperJoint::value_at of the
// opening, as station.cpp does every cycle): on the SO-101 a ball just past the open jaw's tip is
// in contact with the jaw open and far with it closed, and a change of jaw drops the cached answer.
TEST(StationGuard, MeasuresTheCommandedJaw) {
  const RobotModel robot = load_urdf_model(builtin_model_urdf_path("so101"));
  ASSERT_TRUE(robot.gripper());
  const GripperJoint& g = *robot.gripper();
  const auto model = planning::CollisionModel::build(robot);
  const std::vector<double> q(static_cast<size_t>(robot.dof()), 0.0);
  // The jaw's sphere-cover point that moves most between closed and open.
  FkWorkspace fk(robot);
  forward_kinematics(robot, q, fk);
  std::vector<Eigen::Isometry3d> closed(static_cast<size_t>(model->bodies())), open(closed.size());
  model->body_poses(fk, g.value_at(0), closed);
  model->body_poses(fk, g.value_at(1), open);
  Eigen::Vector3d tip = Eigen::Vector3d::Zero();
  double moved = 0;
  size_t k = 0;
  for (const planning::CollisionLink& l : model->links())
    for (const planning::CollisionBody& b : l.bodies) {
      if (l.placement == planning::LinkPlacement::jaw && b.spheres)
        for (const Eigen::Vector3d& c : b.spheres->centers_mm())
          if (const double m = (open[k] * c - closed[k] * c).norm(); m > moved) {
            moved = m;
            tip = open[k] * c;
          }
      ++k;
    }
  ASSERT_GT(moved, 20);
  detail::CollisionGuard guard(std::make_shared<const planning::CollisionChecker>(
      model, std::vector<planning::Obstacle>{{"pebble", planning::SphereObstacle{tip, 4}}}));
  guard.set_jaw(g.value_at(0));
  const double at_closed = guard.clearance_mm(q);
  guard.set_jaw(g.value_at(1));
  const planning::Clearance at_open = guard.clearance_at(q);  // same q: the cache must not answer
  EXPECT_GT(at_closed, 20) << "the pebble is far from the closed jaw";
  EXPECT_TRUE(at_open.contact) << "the pebble overlaps the open jaw's tip: " << at_open.distance_mm << " mm";
  EXPECT_EQ(at_open.distance_mm, 0);
  guard.set_jaw(std::nullopt);  // the checker's own jaw (closed)
  EXPECT_EQ(guard.clearance_mm(q), at_closed);
}

}  // namespace
}  // namespace telearm::station
