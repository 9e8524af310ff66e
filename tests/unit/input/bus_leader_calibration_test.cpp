// The bus leader's calibration (bus_leader.hpp): ticks -> rad against LeRobot's degrees written
// out here from its definition ((present - mid) * 360 / 4095, drive_mode reversing) and against
// literal numbers; the gripper's 0..1 over the range; the default map; the leader inverts the
// follower's own map of the same file (lerobot_calibration.cpp, the Station's import) so a
// leader and a follower calibrated alike agree; the parser takes and refuses exactly what the
// follower's parser does, with the same messages; bad options are refused by name.
#include "telearm/input/bus_leader.hpp"
#include "telearm/model/model_file.hpp"
#include "telearm/station/calibration.hpp"
#include "telearm/station/lerobot_calibration.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

namespace telearm::input {
namespace {

using nlohmann::json;
constexpr double kDeg = M_PI / 180;

json so101_file() {
  return json::parse(R"({
    "shoulder_pan":  {"id": 1, "drive_mode": 0, "homing_offset": -1234, "range_min": 800,  "range_max": 3300},
    "shoulder_lift": {"id": 2, "drive_mode": 0, "homing_offset": 512,   "range_min": 900,  "range_max": 3200},
    "elbow_flex":    {"id": 3, "drive_mode": 1, "homing_offset": 37,    "range_min": 850,  "range_max": 3050},
    "wrist_flex":    {"id": 4, "drive_mode": 0, "homing_offset": -900,  "range_min": 870,  "range_max": 3150},
    "wrist_roll":    {"id": 5, "drive_mode": 0, "homing_offset": 1500,  "range_min": 0,    "range_max": 4095},
    "gripper":       {"id": 6, "drive_mode": 0, "homing_offset": 1024,  "range_min": 2020, "range_max": 3400}
  })");
}

LeaderMotor motor(int drive_mode, int lo, int hi) { return {"m", 1, drive_mode, 0, lo, hi}; }

TEST(BusLeaderCalibration, JointIsLerobotsDegreesInRadians) {
  // Literal numbers: range 1000..3000 (mid 2000); tick 3000 is 1000 * 360 / 4095 = 87.912087912...°.
  EXPECT_NEAR(leader_joint_rad(motor(0, 1000, 3000), 3000), 87.91208791208791 * kDeg, 1e-12);
  EXPECT_NEAR(leader_joint_rad(motor(1, 1000, 3000), 3000), -87.91208791208791 * kDeg, 1e-12);
  EXPECT_EQ(leader_joint_rad(motor(0, 1000, 3000), 2000), 0.0);
  // Half-integer mid: 800..3301 has mid 2050.5.
  EXPECT_NEAR(leader_joint_rad(motor(0, 800, 3301), 2050.5 + 4095.0 / 4), M_PI / 2, 1e-12);
  // Over a seeded sweep, LeRobot's formula written out.
  std::mt19937 rng(17);
  std::uniform_int_distribution<int> tick(0, 4095), lo(0, 2000), width(1, 2095), dm(0, 1);
  for (int k = 0; k < 500; ++k) {
    LeaderMotor mm = motor(dm(rng), lo(rng), 0);
    mm.range_max = mm.range_min + width(rng);
    const int t = tick(rng);
    const double mid = (mm.range_min + mm.range_max) / 2.0;
    const double lerobot_deg = (t - mid) * 360.0 / 4095.0 * (mm.drive_mode ? -1 : 1);
    ASSERT_NEAR(leader_joint_rad(mm, t), lerobot_deg * kDeg, 1e-12) << k;
  }
}

TEST(BusLeaderCalibration, GripperIsZeroToOneOverItsRangeClampedAndReversible) {
  const LeaderMotor g = motor(0, 2020, 3400);
  EXPECT_EQ(leader_gripper_open(g, 2020), 0.0);
  EXPECT_EQ(leader_gripper_open(g, 3400), 1.0);
  EXPECT_DOUBLE_EQ(leader_gripper_open(g, 2710), 0.5);
  EXPECT_DOUBLE_EQ(leader_gripper_open(g, 2365), 0.25);
  EXPECT_EQ(leader_gripper_open(g, 100), 0.0);   // outside the range: clamped, as LeRobot bounds it
  EXPECT_EQ(leader_gripper_open(g, 4095), 1.0);
  const LeaderMotor r = motor(1, 2020, 3400);
  EXPECT_EQ(leader_gripper_open(r, 2020), 1.0);
  EXPECT_DOUBLE_EQ(leader_gripper_open(r, 2365), 0.75);
}

TEST(BusLeaderCalibration, DefaultMapIsTick2048AtZeroAnd4096ATurn) {
  EXPECT_EQ(default_joint_rad(2048), 0.0);
  EXPECT_DOUBLE_EQ(default_joint_rad(3072), M_PI / 2);
  EXPECT_DOUBLE_EQ(default_joint_rad(0), -M_PI);
  EXPECT_DOUBLE_EQ(default_joint_rad(2048 + 4096), 2 * M_PI);
  // Gripper: servo 30..150 deg about tick 2048 = ticks 1365.33..2730.67.
  EXPECT_EQ(default_gripper_open(1000), 0.0);
  EXPECT_NEAR(default_gripper_open(2048), 0.5, 1e-12);
  EXPECT_NEAR(default_gripper_open(2048 + 4096.0 / 6), 1.0, 1e-12);
  EXPECT_EQ(default_gripper_open(3000), 1.0);
}

// The follower's map of the same file (the Station's LeRobot import and the bus backend's
// tick = centre + dir * (servo_deg - 90) * 4096 / 360, as lerobot_calibration_test.cpp writes
// it): the leader reads back the angle the follower was sent.
TEST(BusLeaderCalibration, LeaderInvertsTheFollowersMapOfTheSameFile) {
  const RobotModel model = load_model("so101");
  const LerobotImport imp = import_lerobot_calibration(so101_file(), model, "so101.json");
  const LeaderCalibration leader = parse_leader_calibration(so101_file(), "so101.json");
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> q_deg(-80, 80);
  for (int i = 0; i < model.dof(); ++i) {
    const JointCalibration& j = imp.calibration.joints[static_cast<std::size_t>(i)];
    const LeaderMotor* m = leader.find(j.bus->id);
    ASSERT_NE(m, nullptr);
    for (int k = 0; k < 50; ++k) {
      const double q = q_deg(rng) * kDeg;
      const double servo_deg = imp.calibration.servo_deg(i, q);
      const double tick = j.bus->center_tick + j.bus->dir() * (servo_deg - 90) * 4096.0 / 360.0;
      ASSERT_NEAR(leader_joint_rad(*m, tick), q, 1e-9) << "joint " << i << " q " << q;
    }
  }
}

TEST(BusLeaderCalibration, ParserTakesWhatTheFollowersParserTakes) {
  const LeaderCalibration mine = parse_leader_calibration(so101_file(), "so101.json");
  const auto theirs = parse_lerobot_calibration(so101_file(), "so101.json");
  ASSERT_EQ(mine.motors.size(), theirs.size());
  for (std::size_t i = 0; i < theirs.size(); ++i) {
    EXPECT_EQ(mine.motors[i].name, theirs[i].name);
    EXPECT_EQ(mine.motors[i].id, theirs[i].id);
    EXPECT_EQ(mine.motors[i].drive_mode, theirs[i].drive_mode);
    EXPECT_EQ(mine.motors[i].homing_offset, theirs[i].homing_offset);
    EXPECT_EQ(mine.motors[i].range_min, theirs[i].range_min);
    EXPECT_EQ(mine.motors[i].range_max, theirs[i].range_max);
  }
  EXPECT_EQ(mine.motors.front().id, 1);  // id order
  EXPECT_EQ(mine.find(3)->name, "elbow_flex");
  EXPECT_EQ(mine.find(7), nullptr);
}

std::string refusal(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(accepted)";
}

TEST(BusLeaderCalibration, ParserRefusesWhatTheFollowersParserRefusesWithTheSameMessage) {
  const char* bad[] = {
      R"([1, 2])",
      R"({})",
      R"({"a": 3})",
      R"({"a": {"id": 1, "drive_mode": 0, "homing_offset": 0, "range_min": 1, "range_max": 2, "extra": 1}})",
      R"({"a": {"drive_mode": 0, "homing_offset": 0, "range_min": 1, "range_max": 2}})",
      R"({"a": {"id": 1.5, "drive_mode": 0, "homing_offset": 0, "range_min": 1, "range_max": 2}})",
      R"({"a": {"id": 254, "drive_mode": 0, "homing_offset": 0, "range_min": 1, "range_max": 2}})",
      R"({"a": {"id": 1, "drive_mode": 2, "homing_offset": 0, "range_min": 1, "range_max": 2}})",
      R"({"a": {"id": 1, "drive_mode": 0, "homing_offset": 2000000, "range_min": 1, "range_max": 2}})",
      R"({"a": {"id": 1, "drive_mode": 0, "homing_offset": 0, "range_min": 1, "range_max": 4096}})",
      R"({"a": {"id": 1, "drive_mode": 0, "homing_offset": 0, "range_min": 3000, "range_max": 3000}})",
      R"({"a": {"id": 1, "drive_mode": 0, "homing_offset": 0, "range_min": 1, "range_max": 2},
          "b": {"id": 1, "drive_mode": 0, "homing_offset": 0, "range_min": 1, "range_max": 2}})",
      R"({"a": {"id": 1, "drive_mode": "0", "homing_offset": 0, "range_min": 1, "range_max": 2}})",
  };
  for (const char* text : bad) {
    const json doc = json::parse(text);
    const std::string mine = refusal([&] { (void)parse_leader_calibration(doc, "f.json"); });
    const std::string theirs = refusal([&] { (void)parse_lerobot_calibration(doc, "f.json"); });
    EXPECT_NE(mine, "(accepted)") << text;
    EXPECT_EQ(mine, theirs) << text;
    EXPECT_EQ(mine.rfind("f.json", 0), 0u) << mine;
  }
}

TEST(BusLeaderCalibration, LoadNamesAMissingFileAndBadJson) {
  const auto dir = std::filesystem::path(::testing::TempDir()) / ("bus_leader_cal_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string missing = (dir / "none.json").string();
  EXPECT_NE(refusal([&] { (void)load_leader_calibration(missing); }).find(missing + ": cannot open"), std::string::npos);
  const std::string garbage = (dir / "garbage.json").string();
  std::ofstream(garbage) << "{\"a\": ";
  EXPECT_NE(refusal([&] { (void)load_leader_calibration(garbage); }).find("not JSON"), std::string::npos);
  const std::string good = (dir / "so101.json").string();
  std::ofstream(good) << so101_file().dump();
  const LeaderCalibration c = load_leader_calibration(good);
  EXPECT_EQ(c.source, good);
  EXPECT_EQ(c.motors.size(), 6u);
  std::filesystem::remove_all(dir);
}

TEST(BusLeaderOptions, BadOptionsAreRefusedByName) {
  const auto why = [](const BusLeaderOptions& o) { return refusal([&] { validate(o); }); };
  BusLeaderOptions o;
  EXPECT_EQ(why(o), "(accepted)");
  o.ids = {};
  EXPECT_NE(why(o).find("no servo ids"), std::string::npos);
  o.ids = {1, 2, 2, 4, 5, 6};
  EXPECT_NE(why(o).find("servo id 2 given twice"), std::string::npos);
  o.ids = {1, 2, 3, 4, 5};
  EXPECT_NE(why(o).find("5 servo ids (1, 2, 3, 4, 5) for 5 joints and a gripper (expected 6)"), std::string::npos) << why(o);
  o.has_gripper = false;
  EXPECT_EQ(why(o), "(accepted)");
  o.ids = {1, 2, 3, 4, 253};
  o.protocol = bus::Protocol::dynamixel;
  EXPECT_NE(why(o).find("servo id 253 (expected 0..252 for dynamixel)"), std::string::npos) << why(o);
  o = {};
  o.rate_hz = 50;
  EXPECT_NE(why(o).find("rate 50 Hz (expected 100..1000"), std::string::npos) << why(o);
  o = {};
  o.calibration = parse_leader_calibration(so101_file(), "so101.json");
  EXPECT_EQ(why(o), "(accepted)");
  o.ids = {1, 2, 3, 4, 8, 9};
  EXPECT_NE(why(o).find("so101.json has no motor for servo ids 8, 9"), std::string::npos) << why(o);
  o.ids = {1, 2, 3, 4, 6, 5};  // the file's gripper (id 6) read as a joint
  EXPECT_NE(why(o).find("motor 'gripper' has id 6, but the gripper is the last id, 5"), std::string::npos) << why(o);
  // The constructor refuses the same, before anything is opened.
  EXPECT_THROW(BusLeader([]() -> std::unique_ptr<link::Transport> { throw std::logic_error("not opened"); }, "nowhere", o),
               std::invalid_argument);
}

}  // namespace
}  // namespace telearm::input
