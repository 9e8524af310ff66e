// bus_station_test.cpp — the Station driving the SO-101 (built-in `so101`, six STS3215, ids
// 1..6, jaw on id 6) through the bus backend:
//  - against BusEmulator served in this process on a pty (real bytes), so the servos' registers
//    can be checked independently of what the backend reports: arm, move a joint, q_measured
//    follows and the servo's Present_Position is where the calibration puts it; then faults
//    (drop + corrupt, a silent servo): counted, held in LINK_LOST naming the servo in the
//    state, never re-armed by itself, reset once it answers;
//  - `--robot bussim` as `telearm run` builds it (make_backend spawning telearm-bussim with
//    fault injection on its command line);
//  - a LeRobot calibration (lerobot_calibration.hpp) through the same chain as `telearm run
//    --calibration FILE`: drive_mode 1 turns the servo's ticks the other way for the same joint
//    command, ticks are LeRobot's own (present = mid + q * 4095/360 with its Homing_Offset in the
//    servo), and the joint limits the Station enforces are range_min/max's.
#include <gtest/gtest.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <optional>
#include <nlohmann/json.hpp>
#include <string>
#include <tuple>

#include "emulated_bus.hpp"
#include "eventually.hpp"
#include "telearm/bus/bus_client.hpp"
#include "telearm/link/simulated_arm.hpp"
#include "telearm/bus/emulator.hpp"
#include "telearm/link/serial_transport.hpp"
#include "telearm/model/model_file.hpp"
#include "telearm/station/bus_backend.hpp"
#include "telearm/station/lerobot_calibration.hpp"
#include "telearm/station/station.hpp"

namespace telearm::station {
namespace {

using namespace std::chrono_literals;
using json = nlohmann::json;
constexpr double kDegPerRad = 180.0 / 3.14159265358979323846;

using PtyEmulator = telearm::testing::EmulatedBus;

class BusStation : public ::testing::Test {
 protected:
  void start(std::unique_ptr<RobotBackend> backend, std::optional<Calibration> calibration = std::nullopt, StationOptions options = {}) {
    const RobotModel model = load_model("so101");
    ASSERT_EQ(model.dof(), 5);
    station = std::make_unique<Station>(model, calibration ? *calibration : Calibration::default_for(model), std::move(backend), options);
    station->start(5s);
    ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 5s))
        << to_string(station->snapshot().state);
  }
  void TearDown() override {
    if (station) station->stop();
  }
  json ok(const json& m) {
    const json r = station->handle(m);
    EXPECT_TRUE(r.value("ok", false)) << m.dump() << " -> " << r.dump();
    return r;
  }
  void arm() {
    ok({{"type", "arm"}});
    ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::armed; }, 3s))
        << to_string(station->snapshot().state) << ": " << station->state()["device"].dump();
  }
  bool measured_at(const std::vector<double>& q_deg, std::chrono::milliseconds within) {
    return station->wait_for([&](const StationSnapshot& x) {
      if (!x.measured_valid || x.state == StationState::moving) return false;
      for (size_t i = 0; i < q_deg.size(); ++i)
        if (std::abs(x.q_measured_rad[i] * kDegPerRad - q_deg[i]) > 0.5) return false;
      return true;
    }, within);
  }
  std::unique_ptr<Station> station;
};

bus::EmulatorOptions so101_servos() {
  bus::EmulatorOptions o;
  o.protocol = bus::Protocol::feetech;
  o.model = "sts3215";
  o.ids = {1, 2, 3, 4, 5, 6};
  o.seed = 11;
  o.time_constant_s = 0.02;
  return o;
}

TEST_F(BusStation, So101MovesOnEmulatedServosAndHoldsOnFaults) {
  PtyEmulator bus(so101_servos());
  BusBackendOptions bo;  // feetech, sts3215, ids 1..6: the so101 default
  start(make_bus_backend({link::serial_factory(bus.pty, 1'000'000), "feetech " + bus.pty, {}}, bo));

  arm();
  const std::vector<double> q_deg = {10, -8, 12, 6, -5};
  ok({{"type", "joint_target"}, {"deg", q_deg}});
  ASSERT_TRUE(measured_at(q_deg, 8s)) << station->state().dump();
  // Independently of the backend: the default calibration puts q = 0 at servo 90 deg, one servo
  // degree per joint degree, and servo 90 deg is tick 2048; so joint 1 at 10 deg is 2048 + 10 * 4096/360.
  for (std::size_t j = 0; j < q_deg.size(); ++j)
    EXPECT_NEAR(static_cast<double>(bus.emulator.get(static_cast<std::uint8_t>(j + 1), "Present_Position")),
                2048 + q_deg[j] * 4096.0 / 360.0, 1.5)
        << "joint " << j;
  // The jaw is id 6 and follows the gripper control.
  const auto jaw_before = bus.emulator.get(6, "Present_Position");
  ok({{"type", "gripper"}, {"open", 1.0}});
  EXPECT_TRUE(station->wait_for([&](const StationSnapshot&) { return std::abs(bus.emulator.get(6, "Present_Position") - jaw_before) > 20; }, 3s));

  // Dropped and corrupted status packets: counted, and the station keeps driving.
  bus::EmulatorOptions faults = bus.emulator.options();
  faults.drop_probability = 0.05;
  faults.corrupt_probability = 0.05;
  bus.emulator.set_faults(faults);
  const std::vector<double> q2 = {-6, 5, 8, 0, 4};
  ok({{"type", "joint_target"}, {"deg", q2}});
  ASSERT_TRUE(measured_at(q2, 8s)) << station->state().dump();
  EXPECT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.backend.link.timeouts > 0 && x.backend.link.host_crc_errors > 0; }, 5s));
  json st = station->state();
  EXPECT_GT(st["link"]["timeouts"].get<int>(), 0) << st["link"].dump();
  EXPECT_GT(st["link"]["crc_errors"].get<int>(), 0) << st["link"].dump();
  EXPECT_NE(to_string(station->snapshot().state), std::string("link_lost"));

  // Servo 4 goes silent: LINK_LOST, the state names it, nothing re-arms when it comes back.
  faults.drop_probability = faults.corrupt_probability = 0;
  faults.silent_id = 4;
  bus.emulator.set_faults(faults);
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::link_lost; }, 3s))
      << to_string(station->snapshot().state);
  st = station->state();
  bool named = false;
  for (const json& s : st["device"]["servos"])
    if (s["id"] == 4) {
      named = s["stale"].get<bool>();
      EXPECT_GT(s["missed"].get<int>(), 0);
    } else {
      EXPECT_FALSE(s["stale"].get<bool>()) << s.dump();
    }
  EXPECT_TRUE(named) << st["device"].dump();
  faults.silent_id.reset();
  bus.emulator.set_faults(faults);
  EXPECT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.backend.servo_stale_mask == 0; }, 3s));
  EXPECT_FALSE(station->wait_for([](const StationSnapshot& x) { return x.state != StationState::link_lost; }, 500ms))
      << "left LINK_LOST by itself: " << to_string(station->snapshot().state);
  ok({{"type", "reset"}});
  ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 3s));
  // A broadcast (no reply): the emulator has it a moment later.
  EXPECT_TRUE(station->wait_for([&](const StationSnapshot&) { return bus.emulator.get(1, "Torque_Enable") == 0; }, 1s))
      << "reset leaves the torque off";
  arm();  // and the operator can go on
}

TEST_F(BusStation, RobotBussimSpawnsTheEmulatorWithFaultInjection) {
  BackendOptions bo;
  ::setenv("TELEARM_BUSSIM", TELEARM_BUSSIM_EXE, 1);  // as `telearm run` finds it next to itself
  bo.bus_channels = 6;
  bo.bussim_args = {"--drop", "0.03", "--corrupt", "0.03", "--seed", "5"};
  start(make_backend("bussim", bo));
  const std::string backend = station->welcome()["backend"].get<std::string>();
  EXPECT_EQ(backend.rfind("bussim /dev/pts/", 0), 0u) << backend;
  arm();
  const std::vector<double> q_deg = {-12, 6, 0, 9, 3};
  ok({{"type", "joint_target"}, {"deg", q_deg}});
  EXPECT_TRUE(measured_at(q_deg, 8s)) << station->state().dump();
  EXPECT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.backend.link.retransmits > 0; }, 5s));
  const json st = station->state();
  EXPECT_EQ(st["device"]["servos"].size(), 6u) << st["device"].dump();
  EXPECT_EQ(st["device"]["servos"][5]["id"], 6);
}

// LeRobot's calibration for the emulated SO-101. Homing offsets as LeRobot leaves them in the
// servos (poked into the emulator before connect), so Present_Position is LeRobot's frame; the
// servos start at actual tick 2048, inside every range.
json lerobot_file(int lift_drive_mode) {
  return json{{"shoulder_pan", {{"id", 1}, {"drive_mode", 0}, {"homing_offset", 100}, {"range_min", 900}, {"range_max", 3100}}},
              {"shoulder_lift", {{"id", 2}, {"drive_mode", lift_drive_mode}, {"homing_offset", -150}, {"range_min", 1000}, {"range_max", 3000}}},
              {"elbow_flex", {{"id", 3}, {"drive_mode", 0}, {"homing_offset", 60}, {"range_min", 1200}, {"range_max", 2800}}},
              {"wrist_flex", {{"id", 4}, {"drive_mode", 0}, {"homing_offset", 0}, {"range_min", 1100}, {"range_max", 3100}}},
              {"wrist_roll", {{"id", 5}, {"drive_mode", 0}, {"homing_offset", 0}, {"range_min", 100}, {"range_max", 3995}}},
              {"gripper", {{"id", 6}, {"drive_mode", 0}, {"homing_offset", 30}, {"range_min", 1500}, {"range_max", 2900}}}};
}

TEST_F(BusStation, LerobotCalibrationDirectionTicksAndLimits) {
  const RobotModel model = load_model("so101");
  double lift_delta[2] = {0, 0};
  for (int drive_mode : {0, 1}) {
    SCOPED_TRACE("shoulder_lift drive_mode " + std::to_string(drive_mode));
    const json file = lerobot_file(drive_mode);
    const Calibration cal = import_lerobot_calibration(file, model, "lerobot.json").calibration;
    PtyEmulator bus(so101_servos());
    for (const auto& [name, m] : file.items()) bus.emulator.poke(m["id"].get<std::uint8_t>(), "Homing_Offset", m["homing_offset"].get<int>());
    // The chain `telearm run --robot feetech:DEV --calibration lerobot.json` builds.
    BackendOptions bo;
    bus_map_into(cal, bo);
    StationOptions so;
    std::tie(so.gripper_closed_servo_deg, so.gripper_open_servo_deg) = *cal.gripper_servo_deg();
    start(make_bus_backend({link::serial_factory(bus.pty, 1'000'000), "feetech " + bus.pty, {}}, bus_backend_options(bus::Protocol::feetech, bo)),
          cal, so);
    arm();
    // LeRobot's reading of each servo, from its own formula (motors_bus.py, DEGREES), with
    // drive_mode 1 read as reversed.
    auto lerobot_deg = [&](const char* motor) {
      const json& m = file[motor];
      const double mid = (m["range_min"].get<double>() + m["range_max"].get<double>()) / 2;
      const double present = static_cast<double>(bus.emulator.get(m["id"].get<std::uint8_t>(), "Present_Position"));
      return (m["drive_mode"] == 1 ? -1 : 1) * (present - mid) * 360 / 4095;
    };
    const std::vector<double> q0 = {0, 0, 0, 0, 0};
    ok({{"type", "joint_target"}, {"deg", q0}});
    ASSERT_TRUE(measured_at(q0, 8s)) << station->state().dump();
    const double lift0 = static_cast<double>(bus.emulator.get(2, "Present_Position"));
    const std::vector<double> q1 = {-20, 15, 30, -25, 40};
    ok({{"type", "joint_target"}, {"deg", q1}});
    ASSERT_TRUE(measured_at(q1, 8s)) << station->state().dump();
    const char* motors[] = {"shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"};
    // The servos settle (first-order approach in the emulator): LeRobot reads the commanded angles.
    station->wait_for([&](const StationSnapshot&) {
      for (std::size_t j = 0; j < q1.size(); ++j)
        if (std::abs(lerobot_deg(motors[j]) - q1[j]) > 0.15) return false;
      return true;
    }, 3s);
    for (std::size_t j = 0; j < q1.size(); ++j) EXPECT_NEAR(lerobot_deg(motors[j]), q1[j], 0.15) << motors[j];
    lift_delta[drive_mode] = static_cast<double>(bus.emulator.get(2, "Present_Position")) - lift0;
    EXPECT_NEAR(std::abs(lift_delta[drive_mode]), 15 * 4095.0 / 360, 1.5);
    // LeRobot's homing offsets stayed in the servos (no travel crosses the seam).
    EXPECT_EQ(bus.emulator.get(2, "Homing_Offset"), -150);
    // Limits: elbow_flex's range 1200..2800 is +-800 ticks = +-70.33 deg, narrower than the
    // URDF's +-96.8 deg, so it is the joint's range; the Station keeps its margin inside it.
    const double elbow_half = 800 * 360.0 / 4095;
    EXPECT_NEAR(station->model().upper_limits()[2] * kDegPerRad, elbow_half, 1e-6);
    EXPECT_NEAR(station->model().lower_limits()[2] * kDegPerRad, -elbow_half, 1e-6);
    const double enforced = elbow_half - so.limits.joint_margin_rad * kDegPerRad;
    const json refused = station->handle({{"type", "joint_target"}, {"deg", {-20, 15, enforced + 0.5, -25, 40}}});
    EXPECT_FALSE(refused.value("ok", true)) << refused.dump();
    char range[96];
    std::snprintf(range, sizeof range, "outside the joint's range [%.2f, %.2f] deg", -enforced, enforced);
    EXPECT_NE(refused.value("error", std::string()).find(range), std::string::npos) << refused.dump();
    const std::vector<double> q2 = {-20, 15, enforced - 0.2, -25, 40};
    ok({{"type", "joint_target"}, {"deg", q2}});
    ASSERT_TRUE(measured_at(q2, 8s)) << station->state().dump();
    const double elbow_tick = 2000 + q2[2] * 4095.0 / 360;
    station->wait_for([&](const StationSnapshot&) { return std::abs(bus.emulator.get(3, "Present_Position") - elbow_tick) <= 1.5; }, 3s);
    EXPECT_NEAR(static_cast<double>(bus.emulator.get(3, "Present_Position")), elbow_tick, 1.5);
    // The jaw: open is range_max, closed range_min (LeRobot's 100 % and 0 %).
    ok({{"type", "gripper"}, {"open", 1.0}});
    EXPECT_TRUE(station->wait_for([&](const StationSnapshot&) { return std::abs(bus.emulator.get(6, "Present_Position") - 2900) <= 2; }, 10s))
        << bus.emulator.get(6, "Present_Position");
    ok({{"type", "gripper"}, {"open", 0.0}});
    EXPECT_TRUE(station->wait_for([&](const StationSnapshot&) { return std::abs(bus.emulator.get(6, "Present_Position") - 1500) <= 2; }, 10s))
        << bus.emulator.get(6, "Present_Position");
    station->stop();
    station.reset();
  }
  // The same +15 deg on shoulder_lift: ticks up with drive_mode 0, down with drive_mode 1.
  EXPECT_GT(lift_delta[0], 100);
  EXPECT_LT(lift_delta[1], -100);
}

// telearm-bussim's stdin commands (apps/telearm-bussim/main.cpp), sent the way a parent sends them
// (link::SimulatedArm::command) to the running emulator while a BusClient talks to it over its
// pty: each takes effect on the live bus; a malformed one is refused and changes nothing.
TEST(BusSimCommands, FaultCommandsOnStdinChangeTheRunningBus) {
  using telearm::testing::eventually;
  const std::string log = ::testing::TempDir() + "bussim_commands_" + std::to_string(::getpid()) + ".log";
  std::remove(log.c_str());
  link::SimulatorProcessOptions so;
  so.exe = TELEARM_BUSSIM_EXE;
  so.args = {"--protocol", "feetech", "--ids", "1,2,3", "--exit-on-stdin-eof"};
  so.log_path = log;
  so.ready_timeout = 10s;
  link::SimulatedArm sim(so);
  link::SerialTransport port(sim.pty(), 1'000'000);
  bus::BusClientOptions co;
  co.max_retries = 0;
  bus::BusClient client(port, co);
  const auto answers = [&](std::uint8_t id) { return client.ping(id).ok(); };
  ASSERT_TRUE(answers(1) && answers(2) && answers(3));

  sim.command("silent-id 2");
  EXPECT_TRUE(eventually([&] { return !answers(2); }, 5s)) << "servo 2 still answers after silent-id 2";
  EXPECT_TRUE(answers(1));
  EXPECT_TRUE(answers(3));
  sim.command("error-bits 1:0x20");
  EXPECT_TRUE(eventually([&] {
    const bus::ServoReply r = client.ping(1);
    return r.failure == bus::Failure::error_bits && (r.error & 0x20) != 0;
  }, 5s)) << "servo 1 does not report the overload bit";
  // Malformed: refused (stderr), the faults stay as they were.
  sim.command("drop 2");
  sim.command("silent-id");
  sim.command("no-such-command 1");
  sim.command("clear");
  EXPECT_TRUE(eventually([&] { return answers(2) && client.ping(1).ok(); }, 5s)) << "clear did not restore the bus";
  EXPECT_FALSE(sim.exited().has_value());
  // Each accepted command is echoed as a faults line on stdout (drained into the log): three,
  // none for the refused ones.
  const auto faults_lines = [&] {
    std::ifstream in(log);
    int n = 0;
    for (std::string line; std::getline(in, line);) n += line.find("\"event\":\"faults\"") != std::string::npos;
    return n;
  };
  eventually([&] { return faults_lines() >= 3; }, 5s);
  EXPECT_EQ(faults_lines(), 3) << "faults lines in " << log;
  std::remove(log.c_str());
}

}  // namespace
}  // namespace telearm::station
