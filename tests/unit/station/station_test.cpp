// The Station against the `sim` backend (the firmware's own control logic in-process, behind a
// real protocol v1 session): the state machine, the safety rules, the modes, the scene, the
// waypoint player, grasping, recording and replay — each checked on what the device reports
// (measured pulses through the calibration), not on what the station intended.
#include "telearm/station/station.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/station/recorder.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <random>
#include <thread>

namespace telearm::station {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
constexpr double kDeg = M_PI / 180;

class StationTest : public ::testing::Test {
 protected:
  void SetUp() override { start(); }
  void TearDown() override {
    if (station) station->stop();
    std::remove(db_.c_str());
    std::remove((db_ + "-wal").c_str());
    std::remove((db_ + "-shm").c_str());
    std::remove(cal_path_.c_str());
    std::remove((cal_path_ + ".bak").c_str());
  }

  void start(Scene scene = {}) {
    const RobotModel model = thesis_5dof_model();
    StationOptions o;
    o.recording_db = db_;
    o.calibration_path = cal_path_;
    station = std::make_unique<Station>(model, Calibration::thesis_default(model), make_backend("sim", {}), o, std::move(scene));
    station->start(5s);
    ASSERT_TRUE(wait_state(StationState::idle, 3s)) << to_string(station->snapshot().state);
  }

  json send(const json& m) { return station->handle(m); }
  void ok(const json& m) {
    const json r = send(m);
    ASSERT_TRUE(r.value("ok", false)) << m.dump() << " -> " << r.dump();
  }
  bool wait_state(StationState s, std::chrono::milliseconds timeout) {
    return station->wait_for([s](const StationSnapshot& x) { return x.state == s; }, timeout);
  }
  // Measured within tol of q (deg) and no motion left.
  bool wait_measured(const std::vector<double>& q_deg, double tol_deg, std::chrono::milliseconds timeout) {
    return station->wait_for(
        [&](const StationSnapshot& x) {
          if (!x.measured_valid || x.state == StationState::moving) return false;
          for (size_t i = 0; i < q_deg.size(); ++i)
            if (std::abs(x.q_measured_rad[i] / kDeg - q_deg[i]) > tol_deg) return false;
          return true;
        },
        timeout);
  }
  void arm() {
    ok({{"type", "arm"}});
    ASSERT_TRUE(wait_state(StationState::armed, 2s)) << to_string(station->snapshot().state);
  }
  static Eigen::Vector3d tool_position(const StationSnapshot& s) {
    return {s.T_base_tool_commanded.m[3], s.T_base_tool_commanded.m[7], s.T_base_tool_commanded.m[11]};
  }
  static Eigen::Vector3d measured_tool_position(const StationSnapshot& s) {
    return {s.T_base_tool_measured.m[3], s.T_base_tool_measured.m[7], s.T_base_tool_measured.m[11]};
  }

  std::string db_ = ::testing::TempDir() + "station_test_" + std::to_string(::getpid()) + ".sqlite";
  std::string cal_path_ = ::testing::TempDir() + "station_cal_" + std::to_string(::getpid()) + ".json";
  std::unique_ptr<Station> station;
};

TEST_F(StationTest, StateMachineFromIdleThroughEstopNeverRearmsByItself) {
  // IDLE: motion is refused and nothing moves.
  json r = send({{"type", "joint_target"}, {"deg", {10, 90, 0, 90, 0}}});
  EXPECT_FALSE(r["ok"].get<bool>());
  EXPECT_EQ(r["code"], "bad_state");
  arm();
  ok({{"type", "joint_target"}, {"deg", {20, 80, 10, 90, 0}}});
  EXPECT_TRUE(wait_state(StationState::moving, 1s));
  EXPECT_TRUE(wait_measured({20, 80, 10, 90, 0}, 0.5, 5s)) << "the device never got there";
  EXPECT_TRUE(wait_state(StationState::hold, 1s));

  // E-stop: latched in the station and on the device; arm and motion refused until reset.
  ok({{"type", "estop"}});
  EXPECT_TRUE(wait_state(StationState::estop, 100ms));
  EXPECT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.backend.device == DeviceStatus::estop && !x.backend.outputs_on; }, 1s));
  r = send({{"type", "arm"}});
  EXPECT_EQ(r["code"], "bad_state") << r.dump();
  r = send({{"type", "joint_target"}, {"deg", {30, 80, 10, 90, 0}}});
  EXPECT_EQ(r["code"], "bad_state") << r.dump();
  std::this_thread::sleep_for(200ms);
  EXPECT_EQ(station->snapshot().state, StationState::estop) << "e-stop is latched";
  ok({{"type", "reset"}});
  EXPECT_TRUE(wait_state(StationState::idle, 1s));
  std::this_thread::sleep_for(300ms);
  EXPECT_EQ(station->snapshot().state, StationState::idle) << "reset never arms";
  arm();
}

TEST_F(StationTest, LinkLossGoesLinkLostAndComesBackIdle) {
  arm();
  ok({{"type", "joint_jog"}, {"deg_s", {20, 0, 0, 0, 0}}});
  BackendTestHooks* hooks = station->backend().test_hooks();
  ASSERT_NE(hooks, nullptr);
  hooks->drop_link();
  EXPECT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::link_lost || x.state == StationState::idle; }, 2s));
  EXPECT_TRUE(wait_state(StationState::idle, 5s)) << to_string(station->snapshot().state);
  const StationSnapshot a = station->snapshot();
  std::this_thread::sleep_for(400ms);
  const StationSnapshot b = station->snapshot();
  EXPECT_EQ(b.state, StationState::idle) << "never re-armed by itself";
  EXPECT_NEAR(a.q_measured_rad[0], b.q_measured_rad[0], 1e-9) << "nothing moves after the reconnection";
}

TEST_F(StationTest, DeviceWatchdogFiresWhenTheHostFallsSilent) {
  arm();
  station->backend().test_hooks()->stall_link(true);
  EXPECT_TRUE(wait_state(StationState::link_lost, 2s)) << to_string(station->snapshot().state);
  station->backend().test_hooks()->stall_link(false);
  std::this_thread::sleep_for(300ms);
  EXPECT_EQ(station->snapshot().state, StationState::link_lost) << "only the operator re-arms";
  arm();
}

TEST_F(StationTest, BadMessagesChangeNothing) {
  arm();
  ok({{"type", "joint_target"}, {"deg", {10, 85, 5, 90, 0}}});
  ASSERT_TRUE(wait_measured({10, 85, 5, 90, 0}, 0.5, 5s));
  const StationSnapshot before = station->snapshot();
  const std::uint64_t scene_before = station->scene_version();
  const std::vector<json> bad = {
      json::array(),
      json{{"type", 7}},
      json{{"kind", "joint_target"}},
      json{{"type", "teleport"}},
      json{{"type", "joint_target"}, {"deg", {10, 85, 5, 90}}},
      json{{"type", "joint_target"}, {"deg", {10, 85, 5, 90, "x"}}},
      json{{"type", "joint_target"}, {"deg", {400, 85, 5, 90, 0}}},
      json{{"type", "joint_target"}, {"deg", {10, 85, 5, 90, 0}}, {"speed", 2}},
      json{{"type", "joint_jog"}, {"deg_s", {1e6, 0, 0, 0, 0}}},
      json{{"type", "tool_pose"}, {"position_mm", {1, 2}}, {"zyx_deg", {0, 0, 0}}},
      json{{"type", "mode"}, {"mode", "warp"}},
      json{{"type", "gripper"}, {"open", 1.5}},
      json{{"type", "scene_add"}, {"item", {{"kind", "keep_out_sphere"}, {"center_mm", {0, 0, 0}}, {"radius_mm", -3}}}},
      json{{"type", "scene_remove"}, {"item_id", "nope"}},
      json{{"type", "record"}, {"action", "pause"}},
      json{{"type", "replay"}, {"session", "one"}},
      json{{"type", "waypoints_set"}, {"waypoints", json::array()}},
      json{{"type", "calibration_record_offset"}, {"joint", 9}, {"ref_deg", 0}, {"servo_deg", 90}},
  };
  for (const json& m : bad) {
    const json r = send(m);
    EXPECT_FALSE(r.value("ok", true)) << m.dump();
    EXPECT_TRUE(r.contains("error") && !r["error"].get<std::string>().empty()) << r.dump();
    EXPECT_TRUE(r["code"] == "bad_message" || r["code"] == "not_found") << r.dump();
  }
  std::this_thread::sleep_for(200ms);
  const StationSnapshot after = station->snapshot();
  EXPECT_EQ(station->scene_version(), scene_before);
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(after.q_commanded_rad[static_cast<size_t>(i)], before.q_commanded_rad[static_cast<size_t>(i)], 1e-12);
  EXPECT_EQ(after.mode, Mode::direct);
  EXPECT_EQ(send({{"type", "joint_target"}, {"deg", {10, 85, 5, 90, 0}}, {"id", "x1"}})["id"], "x1");
}

// The calibration procedure over messages: jog the base to a reference pose, record it with the
// servo angle the device reports driving, a second reference shows the joint is reversed, save
// writes the file; the running station keeps its own map throughout.
TEST_F(StationTest, CalibrationProcedureRecordsFromTheDeviceAndSaves) {
  const json running = send({{"type", "calibration_get"}})["calibration"];
  // Disarmed: the servo is not driven, so there is nothing to read; an explicit servo_deg works.
  json r = send({{"type", "calibration_record"}, {"joint", 0}, {"ref_deg", 0}});
  EXPECT_EQ(r["code"], "bad_state") << r.dump();
  arm();
  ok({{"type", "joint_target"}, {"deg", {10, 90, 0, 90, 0}}});
  ASSERT_TRUE(wait_measured({10, 90, 0, 90, 0}, 0.2, 5s));
  // The operator says the base now sits at its 0 deg reference: the servo is at 80 + 10 deg.
  r = send({{"type", "calibration_record"}, {"joint", 0}, {"ref_deg", 0}});
  ASSERT_TRUE(r.value("ok", false)) << r.dump();
  EXPECT_NEAR(r["servo_deg"].get<double>(), 90, 0.15);
  EXPECT_EQ(r["fit"]["references"], 1);
  EXPECT_NEAR(r["procedure"]["calibration"]["joints"][0]["offset_servo_deg"].get<double>(), 90, 0.15);
  // Base at +40 deg (servo 120), which the operator sees at -30 deg: the servo turns it the other way.
  ok({{"type", "joint_target"}, {"deg", {40, 90, 0, 90, 0}}});
  ASSERT_TRUE(wait_measured({40, 90, 0, 90, 0}, 0.2, 5s));
  r = send({{"type", "calibration_record"}, {"joint", 0}, {"ref_deg", -30}});
  ASSERT_TRUE(r.value("ok", false)) << r.dump();
  EXPECT_EQ(r["fit"]["reversed"], true);
  EXPECT_EQ(r["procedure"]["calibration"]["joints"][0]["sign"], -1);
  EXPECT_NEAR(r["procedure"]["calibration"]["joints"][0]["scale"].get<double>(), 1, 0.01);
  EXPECT_TRUE(r.contains("note"));
  // A third, mistyped reference is refused and nothing recorded is lost.
  r = send({{"type", "calibration_record"}, {"joint", 0}, {"ref_deg", 30}, {"servo_deg", 120}});
  EXPECT_EQ(r["code"], "bad_message") << r.dump();
  const json got = send({{"type", "calibration_get"}});
  EXPECT_EQ(got["calibration"], running) << "the running map never changes under the arm";
  EXPECT_EQ(got["procedure"]["references"].size(), 2u);
  EXPECT_EQ(got["procedure"]["changed"], true);
  EXPECT_EQ(got["save_path"], cal_path_);
  // Save writes the pending map; the file loads back to it.
  r = send({{"type", "calibration_save"}});
  ASSERT_TRUE(r.value("ok", false)) << r.dump();
  std::ifstream in(cal_path_);
  ASSERT_TRUE(in);
  const Calibration saved = Calibration::from_json(json::parse(in), cal_path_);
  EXPECT_EQ(saved.to_json(), got["procedure"]["calibration"]);
  saved.validate(thesis_5dof_model());
  // Clearing the joint returns it to the running map.
  r = send({{"type", "calibration_clear"}, {"joint", 0}});
  EXPECT_EQ(r["procedure"]["calibration"], running);
  EXPECT_EQ(send({{"type", "calibration_record"}, {"joint", 9}, {"ref_deg", 0}})["code"], "bad_message");
}

TEST_F(StationTest, ModesGateTheInputs) {
  arm();
  json r = send({{"type", "tool_pose"}, {"position_mm", {150, 0, 250}}, {"zyx_deg", {0, 0, 0}}});
  EXPECT_EQ(r["code"], "bad_state") << "tool poses need a tool mode";
  ok({{"type", "mode"}, {"mode", "inverse"}});
  r = send({{"type", "joint_target"}, {"deg", {10, 85, 5, 90, 0}}});
  EXPECT_EQ(r["code"], "bad_state") << "joint targets need the direct mode";
}

// A tool pose the arm reaches (FK of a configuration inside the calibrated ranges).
Eigen::Isometry3d reachable_pose(const Station& st, double q1_deg) {
  const std::array<double, 5> q = {q1_deg * kDeg, 40 * kDeg, 60 * kDeg, 40 * kDeg, 0};
  return tool_pose(st.model(), std::span<const double>(q.data(), q.size()));
}

json pose_message(const Eigen::Isometry3d& T) {
  const ZyxAngles a = zyx_from_rotation(T.linear());
  const Eigen::Vector3d p = T.translation();
  return {{"type", "tool_pose"}, {"position_mm", {p.x(), p.y(), p.z()}}, {"zyx_deg", {a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg}}};
}

TEST_F(StationTest, InverseRefusesOutOfReachRestrictedGoesToTheNearest) {
  arm();
  Eigen::Isometry3d far = reachable_pose(*station, 0);
  far.translation() *= 2.0;  // twice as far out along the same direction: out of reach
  ok({{"type", "mode"}, {"mode", "inverse"}});
  ok(pose_message(far));
  std::this_thread::sleep_for(500ms);
  StationSnapshot s = station->snapshot();
  EXPECT_EQ(s.step, motion::StepStatus::unreachable);
  EXPECT_NEAR(tool_position(s).z(), 400.2, 1.0) << "inverse: did not move toward an unreachable pose";
  EXPECT_EQ(s.state, StationState::armed);

  ok({{"type", "mode"}, {"mode", "restricted"}});
  ok(pose_message(far));
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::hold; }, 6s)) << motion::to_string(station->snapshot().step);
  s = station->snapshot();
  EXPECT_EQ(s.reachability, Reachability::position_clamped);
  const double gap = (tool_position(s) - far.translation()).norm();
  EXPECT_NEAR(s.residual_mm, gap, 1.0) << "the residual is the distance left to the target";
  EXPECT_GT(tool_position(s).x(), 170) << "moved out toward it";
}

TEST_F(StationTest, KeepOutSphereAcrossThePathIsNeverEntered) {
  arm();
  ok({{"type", "mode"}, {"mode", "restricted"}});
  // The tool sweeps an arc (base -30 -> +30 deg); a sphere sits on the arc's middle.
  const Eigen::Vector3d centre = reachable_pose(*station, 0).translation();
  const double radius = 25;
  ok(pose_message(reachable_pose(*station, -30)));
  ASSERT_TRUE(station->wait_for([&](const StationSnapshot& x) { return (tool_position(x) - reachable_pose(*station, -30).translation()).norm() < 1 && x.state == StationState::hold; }, 6s))
      << tool_position(station->snapshot()).transpose() << " " << motion::to_string(station->snapshot().step) << " " << to_string(station->snapshot().state);
  ok({{"type", "scene_add"}, {"item", {{"kind", "keep_out_sphere"}, {"center_mm", {centre.x(), centre.y(), centre.z()}}, {"radius_mm", radius}}}});
  // Drag the target through the sphere in small steps, as a gizmo does.
  double closest = INFINITY, closest_measured = INFINITY;
  for (int k = 0; k <= 100; ++k) {
    ok(pose_message(reachable_pose(*station, -30 + 0.6 * k)));
    for (int w = 0; w < 3; ++w) {
      std::this_thread::sleep_for(10ms);
      const StationSnapshot s = station->snapshot();
      closest = std::min(closest, (tool_position(s) - centre).norm());
      closest_measured = std::min(closest_measured, (measured_tool_position(s) - centre).norm());
    }
  }
  std::this_thread::sleep_for(1s);
  EXPECT_GE(closest, radius) << "the commanded tool entered the keep-out sphere";
  EXPECT_GE(closest_measured, radius - 1) << "the measured tool entered the keep-out sphere";
  const StationSnapshot s = station->snapshot();
  EXPECT_GT(tool_position(s).y(), reachable_pose(*station, -30).translation().y() + 20)
      << "it moved along the drag (slid or stopped at the surface, not frozen at the start)";
  // As far as the sphere, or (sliding around it, as the thesis's obstacle experiment does) beyond.
  EXPECT_GT(tool_position(s).y(), centre.y() - radius - 40) << "it got as far as the sphere";
}

TEST_F(StationTest, WaypointsPlayPauseResumeAndArrive) {
  arm();
  ok({{"type", "waypoints_set"}, {"waypoints", {{{"deg", {20, 80, 10, 90, 0}}}, {{"deg", {-20, 70, 20, 80, 10}}}, {{"deg", {0, 90, 0, 90, 0}}}}}});
  ok({{"type", "play"}, {"speed", 1}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.playback == PlaybackState::playing; }, 1s));
  std::this_thread::sleep_for(300ms);
  ok({{"type", "pause"}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.playback == PlaybackState::paused; }, 1s));
  std::this_thread::sleep_for(400ms);  // braking
  const StationSnapshot p0 = station->snapshot();
  std::this_thread::sleep_for(300ms);
  const StationSnapshot p1 = station->snapshot();
  EXPECT_NEAR(p0.playback_t_s, p1.playback_t_s, 1e-12) << "paused: the player's clock stands";
  EXPECT_NEAR(p0.q_commanded_rad[0], p1.q_commanded_rad[0], 1e-6) << "paused: the arm stands";
  ok({{"type", "resume"}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.playback == PlaybackState::idle; }, 10s));
  EXPECT_TRUE(wait_measured({0, 90, 0, 90, 0}, 0.5, 3s));
  EXPECT_EQ(station->snapshot().playback_count, 3);
}

TEST_F(StationTest, TaskSpaceWaypointsRecordedFromTeleoperationPlayBack) {
  arm();
  // Record three tool poses by driving there (the operator's teleoperation), then go home.
  const std::vector<std::vector<double>> configs = {{-20, 40, 60, 40, 0}, {0, 50, 50, 50, 20}, {25, 40, 60, 40, -10}};
  std::vector<Eigen::Vector3d> points;
  for (const auto& q : configs) {
    ok({{"type", "joint_target"}, {"deg", q}});
    ASSERT_TRUE(wait_measured(q, 0.5, 5s));
    ok({{"type", "waypoint_add"}, {"space", "task"}});
    points.push_back(tool_position(station->snapshot()));
  }
  ok({{"type", "joint_target"}, {"deg", {0, 90, 0, 90, 0}}});
  ASSERT_TRUE(wait_measured({0, 90, 0, 90, 0}, 0.5, 5s));
  ok({{"type", "play"}, {"speed", 1}});  // faster than the joints' limits, the servo would cut corners
  std::vector<double> closest(points.size(), INFINITY);
  const bool done = station->wait_for(
      [&](const StationSnapshot& x) {
        for (size_t k = 0; k < points.size(); ++k) closest[k] = std::min(closest[k], (tool_position(x) - points[k]).norm());
        return x.playback == PlaybackState::idle && x.state == StationState::hold;
      },
      15s);
  ASSERT_TRUE(done) << to_string(station->snapshot().playback);
  for (size_t k = 0; k < points.size(); ++k) EXPECT_LT(closest[k], 2.0) << "waypoint " << k;
  EXPECT_LT((tool_position(station->snapshot()) - points.back()).norm(), 1.0);
}

TEST_F(StationTest, GraspedObjectFollowsTheToolAndStaysWhereReleased) {
  arm();
  const StationSnapshot s0 = station->snapshot();
  const Eigen::Vector3d tool0 = tool_position(s0);
  const json item = {{"kind", "object"}, {"shape", "box"}, {"size_mm", {30, 30, 30}}, {"position_mm", {tool0.x(), tool0.y(), tool0.z() - 10}}, {"zyx_deg", {0, 0, 0}}};
  const json added = send({{"type", "scene_add"}, {"item", item}});
  ASSERT_TRUE(added["ok"].get<bool>()) << added.dump();
  ok({{"type", "grasp"}});
  ok({{"type", "joint_target"}, {"deg", {30, 70, 20, 90, 0}}});
  ASSERT_TRUE(wait_measured({30, 70, 20, 90, 0}, 0.5, 5s));
  const Eigen::Vector3d tool1 = tool_position(station->snapshot());
  ok({{"type", "release"}});
  const json scene = station->scene();
  const json& obj = scene["items"][0];
  const Eigen::Vector3d p(obj["position_mm"][0], obj["position_mm"][1], obj["position_mm"][2]);
  // The object kept its offset from the tool in the tool's frame: its distance to the tool is kept.
  EXPECT_NEAR((p - tool1).norm(), 10.0, 1e-6);
  EXPECT_GT((p - Eigen::Vector3d(tool0.x(), tool0.y(), tool0.z() - 10)).norm(), 30) << "it moved with the tool";
  EXPECT_EQ(send({{"type", "release"}})["code"], "bad_state");
}

TEST_F(StationTest, RecordThenReplayReproducesTheMotion) {
  arm();
  const json started = send({{"type", "record"}, {"action", "start"}, {"note", "unit test"}});
  ASSERT_TRUE(started["ok"].get<bool>()) << started.dump();
  ok({{"type", "joint_target"}, {"deg", {25, 75, 15, 85, 5}}});
  ASSERT_TRUE(wait_measured({25, 75, 15, 85, 5}, 0.5, 5s));
  ok({{"type", "joint_target"}, {"deg", {-15, 95, -5, 95, -5}}});
  ASSERT_TRUE(wait_measured({-15, 95, -5, 95, -5}, 0.5, 5s));
  const json stopped = send({{"type", "record"}, {"action", "stop"}});
  ASSERT_TRUE(stopped["ok"].get<bool>());
  const std::int64_t id = started["session"].get<std::int64_t>();
  const json list = send({{"type", "sessions"}});
  ASSERT_EQ(list["sessions"].size(), 1u);
  EXPECT_GT(list["sessions"][0]["samples"].get<int>(), 50);
  EXPECT_EQ(list["sessions"][0]["note"], "unit test");
  // State changes (HOLD -> MOVING -> HOLD, twice) were recorded as events, off the control loop.
  EXPECT_GE(list["sessions"][0]["events"].get<int>(), 4) << list.dump();

  // Go elsewhere, then replay: the arm passes the first target and ends at the second.
  ok({{"type", "joint_target"}, {"deg", {0, 90, 0, 90, 0}}});
  ASSERT_TRUE(wait_measured({0, 90, 0, 90, 0}, 0.5, 5s));
  ok({{"type", "replay"}, {"session", id}, {"speed", 2}});
  bool passed_first = false;
  const bool done = station->wait_for(
      [&](const StationSnapshot& x) {
        if (std::abs(x.q_measured_rad[0] / kDeg - 25) < 1) passed_first = true;
        return x.playback == PlaybackState::idle && x.state == StationState::hold;
      },
      10s);
  EXPECT_TRUE(done);
  EXPECT_TRUE(passed_first);
  EXPECT_TRUE(wait_measured({-15, 95, -5, 95, -5}, 0.5, 3s));
}

TEST_F(StationTest, LeaseLossStopsAJog) {
  arm();
  // A fast jog stream, then the lease holder vanishes (no more messages, on_lease_lost).
  for (int k = 0; k < 20; ++k) {
    ok({{"type", "joint_jog"}, {"deg_s", {40, 0, 0, 0, 0}}});
    std::this_thread::sleep_for(20ms);
  }
  station->on_lease_lost();
  EXPECT_TRUE(wait_state(StationState::hold, 1s)) << to_string(station->snapshot().state) << " " << motion::to_string(station->snapshot().step);
  const double q = station->snapshot().q_commanded_rad[0];
  std::this_thread::sleep_for(300ms);
  EXPECT_NEAR(station->snapshot().q_commanded_rad[0], q, 1e-9);
}

TEST_F(StationTest, StateJsonCarriesWhatTheUiDraws) {
  arm();
  const json s = station->state();
  EXPECT_EQ(s["type"], "state");
  EXPECT_EQ(s["state"], "ARMED");
  EXPECT_EQ(s["q_commanded_deg"].size(), 5u);
  EXPECT_EQ(s["frames_commanded"].size(), s["frames_measured"].size());
  EXPECT_GE(s["frames_commanded"].size(), 6u);
  EXPECT_EQ(s["frames_commanded"][0].size(), 12u);
  EXPECT_TRUE(s["tool"].contains("approach_deg"));
  EXPECT_TRUE(s["tool"].contains("frame3"));
  EXPECT_EQ(s["device"]["status"], "armed");
  const json w = station->welcome();
  EXPECT_EQ(w["model"]["dof"], 5);
  EXPECT_EQ(w["model"]["links"].size() + 1, s["frames_commanded"].size());
  // Home (vertical) tool position from the measured arm agrees with the model's FK.
  const RobotModel m = thesis_5dof_model();
  const Eigen::Isometry3d T = tool_pose(m, as_span(m.home()));
  EXPECT_NEAR(s["tool"]["position_mm"][2].get<double>(), T.translation().z(), 1.0);
}

}  // namespace
}  // namespace telearm::station
