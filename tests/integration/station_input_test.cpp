// Issue 17's input sources through the whole station: a simulated potentiometer leader (our
// leader firmware in simavr, its ADC pins set through telearm-avrsim's --adc-pty) drives the
// follower (our follower firmware in a second simavr) through the engage guard, the ramp,
// following, the clutch, the relative mapping with scaling and the stale stop; a serial IMU
// (telearm-imu-sim on a real pty) turns the tool through the clutch, or by its tilt moves it
// (the tilt mapping). The checks are the
// follower firmware's own telemetry (the measured pulses, through the calibration) and the
// kinematics, not the station's intent alone.
#include "cli/process_helpers.hpp"

#include "emulated_bus.hpp"

#include "telearm/input/bus_leader.hpp"
#ifdef TELEARM_LEADER_FIRMWARE_ELF
#include "telearm/input/pot_leader.hpp"
#endif
#include "telearm/input/serial_imu.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/station/station.hpp"

#include <signal.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <functional>
#include <vector>

namespace telearm::station {
namespace {

using namespace std::chrono_literals;
using nlohmann::json;
using Clock = std::chrono::steady_clock;
constexpr double kDeg = M_PI / 180;

// The commanded tool frame's rotation and point (FK of the commanded joints, from the snapshot).
Eigen::Matrix3d R(const StationSnapshot& x) {
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m(r, c) = x.T_base_tool_commanded.m[static_cast<std::size_t>(4 * r + c)];
  return m;
}
Eigen::Vector3d p(const StationSnapshot& x) {
  return {x.T_base_tool_commanded.m[3], x.T_base_tool_commanded.m[7], x.T_base_tool_commanded.m[11]};
}

class StationInput : public ::testing::Test {
 protected:
  // The follower: our firmware in simavr where this tree builds it, else its logic (the sim backend).
  void start_station(std::unique_ptr<input::InputDevice> device, InputSource source, const RobotModel& model = thesis_5dof_model(),
                     const std::function<void(Station&)>& before_start = {}) {
    StationOptions o;
    o.collision = false;
#ifdef TELEARM_FIRMWARE_ELF
    ::setenv("TELEARM_FIRMWARE_ELF", TELEARM_FIRMWARE_ELF, 1);
    BackendOptions bo;
    bo.self_exe = TELEARM_AVRSIM_EXE;  // telearm-avrsim is found next to it
    station = std::make_unique<Station>(model, Calibration::thesis_default(model), make_backend("avrsim", bo), o);
#else
    station = std::make_unique<Station>(model, Calibration::thesis_default(model), make_backend("sim", {}), o);
#endif
    station->add_input_device(source, std::move(device));
    if (before_start) before_start(*station);
    station->start(20s);
    ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle && x.measured_valid; }, 20s))
        << to_string(station->snapshot().state);
    ok({{"type", "arm"}});
    ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::armed; }, 5s));
  }
  void TearDown() override {
    if (station) station->stop();
  }
  json send(const json& m) { return station->handle(m); }
  void ok(const json& m) {
    const json r = send(m);
    ASSERT_TRUE(r.value("ok", false)) << m.dump() << " -> " << r.dump();
  }
  std::vector<double> q_commanded() const {
    const StationSnapshot s = station->snapshot();
    return {s.q_commanded_rad.begin(), s.q_commanded_rad.begin() + s.dof};
  }
  // The follower's measured joints (its firmware's telemetry) within tol of q (rad), at rest.
  bool wait_measured(const std::vector<double>& q, double tol_rad, std::chrono::milliseconds timeout) {
    return station->wait_for(
        [&](const StationSnapshot& x) {
          if (!x.measured_valid) return false;
          for (std::size_t i = 0; i < q.size(); ++i)
            if (std::abs(x.q_measured_rad[i] - q[i]) > tol_rad) return false;
          return true;
        },
        timeout);
  }
  std::unique_ptr<Station> station;
};

#ifdef TELEARM_LEADER_FIRMWARE_ELF  // the firmware trees (Release): both arms in simavr
input::PotLeaderSimOptions leader_sim_options() {
  input::PotLeaderSimOptions o;
  o.avrsim_exe = TELEARM_AVRSIM_EXE;
  o.leader_elf = TELEARM_LEADER_FIRMWARE_ELF;
  return o;
}

TEST_F(StationInput, PotLeaderEngagesOnlyWhenCloseRampsInFollowsClutchesScalesAndHoldsWhenStale) {
  const input::PotLeaderCalibration cal = input::default_pot_leader_calibration();
  input::PotLeaderSim leader(cal, leader_sim_options());
  ASSERT_NO_FATAL_FAILURE(start_station(leader.make_device(), InputSource::leader));
  const std::vector<double> q0 = q_commanded();
  ASSERT_EQ(q0.size(), 5u);
  std::array<double, 5> lq{};
  auto leader_seen = [&](const std::array<double, 5>& want) {  // the station has the leader's new pose
    return station->wait_for(
        [&](const StationSnapshot& x) {
          (void)x;
          const SourceSample s = station->inputs().latest(InputSource::leader);
          if (!s.joints) return false;
          for (std::size_t i = 0; i < 5; ++i)
            if (std::abs(s.q.q[i] - want[i]) > 0.6 * kDeg) return false;
          return true;
        },
        5s);
  };
  // The operator's hand: the pots move there in steps of at most 2 degrees, each seen by the
  // station before the next (a leader that jumps is refused: input_hub.hpp).
  bool started = false;
  auto set_leader = [&](std::initializer_list<double> offsets_deg) {
    std::array<double, 5> to = lq;
    std::size_t i = 0;
    for (double d : offsets_deg) {
      to[i] = q0[i] + d * kDeg;
      ++i;
    }
    if (!started) {  // where the pots are at the start does not matter: nothing is engaged
      started = true;
      lq = to;
      leader.set_angles(lq);
      return;
    }
    double far = 0;
    for (std::size_t j = 0; j < 5; ++j) far = std::max(far, std::abs(to[j] - lq[j]));
    const int steps = std::max(1, static_cast<int>(std::ceil(far / (2 * kDeg))));
    const std::array<double, 5> from = lq;
    for (int k = 1; k <= steps; ++k) {
      for (std::size_t j = 0; j < 5; ++j) lq[j] = from[j] + (to[j] - from[j]) * k / steps;
      leader.set_angles(lq);
      if (k < steps) {
        ASSERT_TRUE(leader_seen(lq)) << "step " << k << " of " << steps;
      }
    }
  };

  // The browser drives until the leader is selected; then the browser's jogs are refused.
  set_leader({40, 0, 0, 0, 0});
  ASSERT_TRUE(leader_seen(lq));
  ok({{"type", "input_select"}, {"source", "leader"}});
  json r = send({{"type", "joint_jog"}, {"deg_s", {10, 0, 0, 0, 0}}});
  EXPECT_EQ(r.value("code", ""), "bad_state") << r.dump();
  EXPECT_NE(r.value("error", "").find("the leader drives the arm"), std::string::npos) << r.dump();

  // 40 degrees apart on joint 0: the engage guard refuses, naming the joint, and nothing moves.
  r = send({{"type", "clutch"}, {"engaged", true}});
  EXPECT_EQ(r.value("code", ""), "bad_state") << r.dump();
  EXPECT_TRUE(r.value("error", "").find("differ by 39.") != std::string::npos || r.value("error", "").find("differ by 40.") != std::string::npos)
      << r.dump();  // 40 degrees to the leader's half-count resolution
  EXPECT_NE(r.value("error", "").find("at joint 0"), std::string::npos) << r.dump();
  EXPECT_FALSE(station->wait_for([&](const StationSnapshot& x) { return std::abs(x.q_commanded_rad[0] - q0[0]) > 0.1 * kDeg; }, 400ms));

  // 12 degrees apart: engages, ramps in no faster than the ramp speed (0.5 rad/s: 12 deg in
  // >= 0.42 s), then follows; the follower's firmware reports the leader's pose.
  set_leader({12, 0, -8, 0, 0});
  ASSERT_TRUE(leader_seen(lq));
  const auto t_engage = Clock::now();
  r = send({{"type", "clutch"}, {"engaged", true}});
  ASSERT_TRUE(r.value("ok", false)) << r.dump();
  EXPECT_EQ(r.value("status", ""), "ramping");
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.input_status == input::FollowStatus::following; }, 5s));
  EXPECT_GE(std::chrono::duration<double>(Clock::now() - t_engage).count(), 0.4);
  ASSERT_TRUE(wait_measured({lq.begin(), lq.end()}, 1.5 * kDeg, 5s));
  EXPECT_EQ(Station::state_to_json(station->snapshot(), station->model())["input"]["status"], "following");

  // Moving the leader moves the follower (measured by its firmware).
  set_leader({-15, 10, 5, 20, -30});
  ASSERT_TRUE(wait_measured({lq.begin(), lq.end()}, 1.5 * kDeg, 8s));

  // Disengaged, the leader moves freely and the follower stays.
  ok({{"type", "clutch"}, {"engaged", false}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::hold; }, 3s));  // decelerated
  const std::vector<double> q_held = q_commanded();
  set_leader({0, 0, 0, 0, 0});
  ASSERT_TRUE(leader_seen(lq));
  EXPECT_FALSE(station->wait_for([&](const StationSnapshot& x) { return std::abs(x.q_commanded_rad[0] - q_held[0]) > 0.5 * kDeg; }, 400ms));

  // The relative mapping at scale 0.5: engaging takes both poses as references (no jump,
  // though they differ by 15 degrees now); 20 degrees on the leader are 10 on the follower.
  ok({{"type", "input_select"}, {"source", "leader"}, {"mapping", "relative"}});
  ok({{"type", "input_scale"}, {"source", "leader"}, {"scale", 0.5}});
  ok({{"type", "clutch"}, {"engaged", true}});
  EXPECT_FALSE(station->wait_for([&](const StationSnapshot& x) { return std::abs(x.q_commanded_rad[0] - q_held[0]) > 0.5 * kDeg; }, 300ms));
  set_leader({20, 0, 0, 0, 0});
  std::vector<double> want = q_held;
  want[0] += 0.5 * 20 * kDeg;
  ASSERT_TRUE(wait_measured(want, 1.5 * kDeg, 8s));

  // The leader's simulator dies: within the stale window plus a cycle the follower stops
  // following and holds (HOLD), and says why; it does not re-engage by itself.
  ASSERT_EQ(::kill(leader.pid(), SIGKILL), 0);
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return !x.input_engaged && x.state == StationState::hold; }, 3s))
      << to_string(station->snapshot().state);
  const StationSnapshot s = station->snapshot();
  EXPECT_NE(std::string(s.input_reason.data()).find("stale"), std::string::npos) << s.input_reason.data();
  r = send({{"type", "clutch"}, {"engaged", true}});
  EXPECT_EQ(r.value("code", ""), "bad_state") << r.dump();
}

#endif

// An unpowered bus-servo arm (six emulated Feetech STS3215 on a real pty; their positions set
// "by hand" while their torque is off) leads the follower (the firmware's logic: the sim backend).
TEST_F(StationInput, BusLeaderDrivesTheFollowerAndASilentServoStopsIt) {
  bus::EmulatorOptions eo;
  eo.protocol = bus::Protocol::feetech;
  eo.model = "sts3215";
  eo.ids = {1, 2, 3, 4, 5, 6};
  telearm::testing::EmulatedBus rig(eo);
  input::BusLeaderOptions lo;
  lo.reply_timeout = 50ms;  // a busy machine's pty
  const RobotModel model = thesis_5dof_model();
  StationOptions o;
  o.collision = false;
  station = std::make_unique<Station>(model, Calibration::thesis_default(model), make_backend("sim", {}), o);
  station->add_input_device(InputSource::leader, input::make_bus_leader(rig.pty, lo));
  station->start(10s);
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 10s));
  ok({{"type", "arm"}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::armed; }, 5s));
  const std::vector<double> q0 = q_commanded();
  // The default leader map: tick 2048 = 0 rad, 4096 ticks a turn (docs/input-bus.md).
  auto put_leader = [&](const std::vector<double>& q) {
    for (std::size_t i = 0; i < 5; ++i) rig.emulator.set_present_position(static_cast<std::uint8_t>(i + 1), std::lround(2048 + q[i] * 4096 / (2 * M_PI)));
    rig.emulator.set_present_position(6, 2048);
  };
  auto leader_seen = [&](const std::vector<double>& q) {
    return station->wait_for([&](const StationSnapshot&) {
      const SourceSample x = station->inputs().latest(InputSource::leader);
      if (!x.joints) return false;
      for (std::size_t i = 0; i < 5; ++i)
        if (std::abs(x.q.q[i] - q[i]) > 0.2 * kDeg) return false;
      return true;
    }, 5s);
  };
  // The operator's hand: the horns turn there in steps of at most 2 degrees, each seen by the
  // station before the next (a leader that jumps is refused: input_hub.hpp).
  std::vector<double> at;
  auto set_leader = [&](const std::vector<double>& q) {
    if (at.empty()) {
      at = q;
      put_leader(q);
      return;
    }
    double far = 0;
    for (std::size_t j = 0; j < 5; ++j) far = std::max(far, std::abs(q[j] - at[j]));
    const int steps = std::max(1, static_cast<int>(std::ceil(far / (2 * kDeg))));
    const std::vector<double> from = at;
    for (int k = 1; k <= steps; ++k) {
      for (std::size_t j = 0; j < 5; ++j) at[j] = from[j] + (q[j] - from[j]) * k / steps;
      put_leader(at);
      if (k < steps) {
        ASSERT_TRUE(leader_seen(at)) << "step " << k << " of " << steps;
      }
    }
  };
  std::vector<double> q = q0;
  q[1] += 6 * kDeg;
  q[3] -= 9 * kDeg;
  set_leader(q);
  // What the operator may not do: select a source telearm run was not given, clutch the
  // browser, hand the phone's clutch a clutch message.
  json r = send({{"type", "input_select"}, {"source", "imu"}});
  EXPECT_EQ(r.value("code", ""), "bad_state") << r.dump();
  EXPECT_NE(r.value("error", "").find("no imu was given to telearm run"), std::string::npos) << r.dump();
  r = send({{"type", "clutch"}, {"engaged", true}});
  EXPECT_NE(r.value("error", "").find("the browser has no clutch"), std::string::npos) << r.dump();
  ok({{"type", "input_select"}, {"source", "phone"}});
  r = send({{"type", "clutch"}, {"engaged", true}});
  EXPECT_NE(r.value("error", "").find("the phone's clutch is its hold-to-move button"), std::string::npos) << r.dump();
  ok({{"type", "input_select"}, {"source", "leader"}});
  ASSERT_TRUE(leader_seen(q));
  ok({{"type", "clutch"}, {"engaged", true}});
  ASSERT_TRUE(wait_measured(q, 0.5 * kDeg, 8s));
  q[0] += 20 * kDeg;
  q[2] += 10 * kDeg;
  set_leader(q);
  ASSERT_TRUE(wait_measured(q, 0.5 * kDeg, 8s));
  // Servo 2 reads 90 degrees away from one sample to the next (a misread, a slipped horn):
  // faster than a hand moves it, so the hub refuses the sample and the follower lets go where
  // it is, naming the joint; it never moves toward the jump.
  std::vector<double> jumped = q;
  jumped[1] -= 90 * kDeg;
  put_leader(jumped);
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return !x.input_engaged; }, 3s));
  EXPECT_NE(std::string(station->snapshot().input_reason.data()).find("the leader's joint 1 'shoulder' jumped 90 deg"), std::string::npos)
      << station->snapshot().input_reason.data();
  EXPECT_FALSE(station->wait_for([&](const StationSnapshot& x) { return std::abs(x.q_commanded_rad[1] - q[1]) > 0.5 * kDeg; }, 400ms))
      << "moved toward the jump: " << station->snapshot().q_commanded_rad[1] / kDeg << " deg";
  EXPECT_GE(station->inputs().latest(InputSource::leader).jumps, 1u);
  EXPECT_NE(station->inputs().info(InputSource::leader).last_device_error.find("jumped"), std::string::npos);
  // Back where it was, the operator engages again (nothing re-engaged by itself).
  put_leader(q);
  ASSERT_TRUE(leader_seen(q));
  EXPECT_FALSE(station->snapshot().input_engaged);
  ok({{"type", "clutch"}, {"engaged", true}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.input_status == input::FollowStatus::following; }, 5s));
  // Servo 3 stops answering: the leader drops its samples (never half a pose), the stream goes
  // stale and the follower holds.
  bus::EmulatorOptions faults = eo;
  faults.silent_id = 3;
  rig.emulator.set_faults(faults);
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return !x.input_engaged && x.state == StationState::hold; }, 5s))
      << to_string(station->snapshot().state) << " " << station->snapshot().input_reason.data();
  EXPECT_NE(std::string(station->snapshot().input_reason.data()).find("stale"), std::string::npos);
  EXPECT_GE(station->inputs().info(InputSource::leader).device_errors, 1u);
}

TEST_F(StationInput, SerialImuTurnsTheToolThroughTheClutchAndStopsWhenItGoesSilent) {
  // 20 deg/s of yaw about the IMU's vertical (NED: down), 50 lines a second.
  const auto log = std::filesystem::temp_directory_path() / ("station_imu_" + std::to_string(::getpid()) + ".log");
  telearm::testing::Background sim(std::string(TELEARM_IMU_SIM_EXE) + " --format quat --rate-hz 50 --yaw-deg-s 20", log.string());
  const std::string pty = sim.read_line(10s);
  ASSERT_EQ(pty.rfind("/dev/", 0), 0u) << pty;
  ASSERT_NO_FATAL_FAILURE(start_station(input::make_serial_imu(pty, 115200), InputSource::imu));
  ok({{"type", "mode"}, {"mode", "inverse"}});
  ok({{"type", "input_select"}, {"source", "imu"}});
  // The tool turns in place by the IMU's rotation since engaging, as far as the five-joint arm
  // can (the turn's part about the tool's approach axis: the wrist's roll): the tool's commanded
  // frame (FK of the commanded joints) turns, its point stays.
  const StationSnapshot before = station->snapshot();
  ok({{"type", "clutch"}, {"engaged", true}});
  ASSERT_TRUE(station->wait_for([&](const StationSnapshot& x) { return Eigen::AngleAxisd(R(x) * R(before).transpose()).angle() > 10 * kDeg; }, 5s));
  const StationSnapshot turned = station->snapshot();
  EXPECT_LT((p(turned) - p(before)).norm(), 2.0);
  // About the tool's approach axis (z of the tool frame), the one turn a five-joint arm's wrist
  // makes in place.
  const Eigen::AngleAxisd turn(R(turned) * R(before).transpose());
  EXPECT_GT(std::abs(turn.axis().dot(R(before).col(2))), 0.95) << turn.axis().transpose() << " vs approach " << R(before).col(2).transpose();
  // Disengaged: the IMU keeps turning, the tool does not.
  ok({{"type", "clutch"}, {"engaged", false}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::hold; }, 3s));
  const StationSnapshot held = station->snapshot();
  EXPECT_FALSE(station->wait_for([&](const StationSnapshot& x) { return Eigen::AngleAxisd(R(x) * R(held).transpose()).angle() > 0.5 * kDeg; }, 400ms));
  // Engaged again, then the IMU goes silent: stale, the arm holds.
  ok({{"type", "clutch"}, {"engaged", true}});
  sim.stop();
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return !x.input_engaged && x.state == StationState::hold; }, 3s));
  EXPECT_NE(std::string(station->snapshot().input_reason.data()).find("stale"), std::string::npos);
  std::error_code ec;
  std::filesystem::remove(log, ec);
}

TEST_F(StationInput, TiltedImuMovesTheToolForwardKeepingItsOrientationAndStopsWhenItGoesSilent) {
  // A MinIMU-9 (its firmware's "!ANG:" lines, NED: the station's default frame, auto, takes ned
  // from the lines themselves) held level, then on cue tilted forward (nose down: the pitch
  // falls at 20 deg/s to -20 deg).
  const auto log = std::filesystem::temp_directory_path() / ("station_imu_tilt_" + std::to_string(::getpid()) + ".log");
  telearm::testing::Background sim(std::string(TELEARM_IMU_SIM_EXE) +
                                       " --format ang --rate-hz 50 --yaw-deg-s 0 --yaw0-deg 57 --pitch-deg-s -20 --pitch-max-deg 20 --pitch-on-sigusr1",
                                   log.string());
  const std::string pty = sim.read_line(10s);
  ASSERT_EQ(pty.rfind("/dev/", 0), 0u) << pty;
  ASSERT_NO_FATAL_FAILURE(start_station(input::make_serial_imu(pty, 115200), InputSource::imu));
  ok({{"type", "mode"}, {"mode", "inverse"}});
  ok({{"type", "input_select"}, {"source", "imu"}, {"mapping", "tilt"}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.input_device_mapping == input::OrientationMapping::tilt; }, 3s));
  EXPECT_EQ(Station::state_to_json(station->snapshot(), station->model())["input"].value("mapping", ""), "tilt");
  ok({{"type", "clutch"}, {"engaged", true}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.input_engaged; }, 3s)) << station->snapshot().input_reason.data();
  // Level (no tilt since engaging, whatever its compass yaw): the tool stays.
  const StationSnapshot before = station->snapshot();
  EXPECT_FALSE(station->wait_for([&](const StationSnapshot& x) { return (p(x) - p(before)).norm() > 0.5; }, 300ms));
  // Tilted forward: the tool point moves along the base's +x, its orientation held.
  ASSERT_EQ(::kill(sim.pid(), SIGUSR1), 0);
  double worst_turn_rad = 0, worst_sideways_mm = 0;
  const bool moved = station->wait_for(
      [&](const StationSnapshot& x) {
        const Eigen::Vector3d d = p(x) - p(before);
        worst_turn_rad = std::max(worst_turn_rad, Eigen::AngleAxisd(R(x) * R(before).transpose()).angle());
        worst_sideways_mm = std::max(worst_sideways_mm, Eigen::Vector2d(d.y(), d.z()).norm());
        return d.x() > 10;
      },
      10s);
  ASSERT_TRUE(moved) << "moved " << (p(station->snapshot()) - p(before)).transpose() << " mm; " << station->snapshot().input_reason.data();
  EXPECT_TRUE(station->snapshot().input_engaged);
  EXPECT_LT(worst_turn_rad, 1 * kDeg);
  EXPECT_LT(worst_sideways_mm, 2.0);
  // The IMU goes silent: stale, the tool stops and stays.
  sim.stop();
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return !x.input_engaged && x.state == StationState::hold; }, 3s))
      << to_string(station->snapshot().state);
  EXPECT_NE(std::string(station->snapshot().input_reason.data()).find("stale"), std::string::npos);
  const StationSnapshot stopped = station->snapshot();
  EXPECT_LT(Eigen::AngleAxisd(R(stopped) * R(before).transpose()).angle(), 1 * kDeg);
  EXPECT_FALSE(station->wait_for([&](const StationSnapshot& x) { return (p(x) - p(stopped)).norm() > 0.2; }, 400ms));
  std::error_code ec;
  std::filesystem::remove(log, ec);
}

// The phone's samples as the page sends them (input_sample): the deadman engages, the tool turns
// with a slow turn, and a sample that turns 90 degrees from one to the next (a heading that
// re-aligned) is refused by the hub: the arm lets go where it is, says why, and the phone must
// let go of its button and press again.
TEST_F(StationInput, PhoneThatJumpsIsLetGoOfAndMustBePressedAgain) {
  const RobotModel model = thesis_5dof_model();
  StationOptions o;
  o.collision = false;
  station = std::make_unique<Station>(model, Calibration::thesis_default(model), make_backend("sim", {}), o);
  station->start(10s);
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 10s));
  ok({{"type", "arm"}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::armed; }, 5s));
  ok({{"type", "mode"}, {"mode", "inverse"}});
  ok({{"type", "input_select"}, {"source", "phone"}});
  auto sample = [&](double yaw_deg, bool deadman) {
    const Eigen::Quaterniond q(Eigen::AngleAxisd(yaw_deg * kDeg, Eigen::Vector3d::UnitZ()));
    return send({{"type", "input_sample"}, {"source", "phone"}, {"orientation_wxyz", {q.w(), q.x(), q.y(), q.z()}}, {"deadman", deadman}});
  };
  // The page streams at ~60 Hz; here a sample every ~15 ms while waiting on each condition.
  auto stream_until = [&](double& yaw_deg, double step_deg, bool deadman, auto pred, std::chrono::milliseconds timeout) {
    const auto end = Clock::now() + timeout;
    while (Clock::now() < end) {
      yaw_deg += step_deg;
      const json r = sample(yaw_deg, deadman);
      if (!r.value("ok", false)) ADD_FAILURE() << r.dump();
      if (station->wait_for(pred, 15ms)) return true;
    }
    return false;
  };
  double yaw = 0;
  ASSERT_TRUE(stream_until(yaw, 0, true, [](const StationSnapshot& x) { return x.input_engaged; }, 3s)) << station->snapshot().input_reason.data();
  const StationSnapshot before = station->snapshot();
  // 0.5 degree a sample (~30 deg/s): the tool turns with it.
  ASSERT_TRUE(stream_until(yaw, 0.5, true, [&](const StationSnapshot& x) { return Eigen::AngleAxisd(R(x) * R(before).transpose()).angle() > 5 * kDeg; }, 5s));
  // 90 degrees at once: refused, let go of, named.
  yaw += 90;
  ASSERT_TRUE(sample(yaw, true).value("ok", false));
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return !x.input_engaged; }, 2s));
  const StationSnapshot let_go = station->snapshot();
  EXPECT_NE(std::string(let_go.input_reason.data()).find("the phone turned 90 deg in"), std::string::npos) << let_go.input_reason.data();
  EXPECT_GE(station->inputs().latest(InputSource::phone).jumps, 1u);
  EXPECT_NE(Station::state_to_json(let_go, station->model())["input"]["sources"][3].value("last_error", "").find("turned"), std::string::npos);
  // Held: the same (jumped) orientation keeps coming with the button held; nothing re-engages
  // and the tool does not turn toward it.
  EXPECT_FALSE(stream_until(yaw, 0, true, [](const StationSnapshot& x) { return x.input_engaged; }, 400ms));
  EXPECT_LT(Eigen::AngleAxisd(R(station->snapshot()) * R(let_go).transpose()).angle(), 6 * kDeg) << "turned toward the jump";
  // Let go and pressed again: engaged from where the phone is now.
  // (Let go for a few control cycles: the loop reads the newest sample once a cycle, so a
  // release shorter than a cycle is not seen, as with a real button.)
  const std::uint64_t released_at = station->snapshot().seq;
  ASSERT_TRUE(stream_until(yaw, 0, false, [&](const StationSnapshot& x) { return !x.input_engaged && x.seq > released_at + 3; }, 2s));
  ASSERT_TRUE(stream_until(yaw, 0, true, [](const StationSnapshot& x) { return x.input_engaged; }, 3s)) << station->snapshot().input_reason.data();
}

}  // namespace
}  // namespace telearm::station
