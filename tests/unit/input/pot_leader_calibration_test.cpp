// PotLeaderCalibration: the documented default, the JSON file format and every refusal, and the
// conversion counts <-> angles checked against hand-computed values (tests/unit/input).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>

#include "telearm/input/pot_leader.hpp"

namespace ti = telearm::input;

namespace {

// The message of the std::invalid_argument that parsing `text` throws ("" when it does not).
std::string refusal(const std::string& text) {
  try {
    ti::parse_pot_leader_calibration(text, "test.json");
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(PotLeaderCalibration, DefaultIsFiveCentred270DegreePotsAndAGripperOnA5) {
  const auto c = ti::default_pot_leader_calibration();
  ASSERT_EQ(c.joints.size(), 5u);
  for (const auto& j : c.joints) {
    EXPECT_DOUBLE_EQ(j.zero_counts, 511.5);
    EXPECT_NEAR(j.rad_per_count, 4.71238898038469 / 1023.0, 1e-15);  // 270 degrees = 4.712389 rad
  }
  ASSERT_TRUE(c.gripper.has_value());
  EXPECT_EQ(c.gripper->channel, 5);
  EXPECT_NO_THROW(c.validate());
  // The two ends of the travel are -135 and +135 degrees, the middle 0.
  const std::uint16_t ends[6] = {0, 1023, 511, 512, 0, 1023};
  const auto s = c.to_sample(ends, 7);
  EXPECT_EQ(s.count, 5);
  EXPECT_NEAR(s.q[0] * 180 / std::numbers::pi, -135.0, 1e-9);
  EXPECT_NEAR(s.q[1] * 180 / std::numbers::pi, 135.0, 1e-9);
  EXPECT_NEAR(s.q[2] + s.q[3], 0.0, 1e-12);  // 511 and 512 sit half a count either side of 0
  EXPECT_TRUE(s.has_gripper);
  EXPECT_DOUBLE_EQ(s.gripper_open, 1.0);
  EXPECT_EQ(s.device_seq, 7u);
}

TEST(PotLeaderCalibration, ParsesTheDocumentedFile) {
  const auto c = ti::parse_pot_leader_calibration(
      R"({"joints":[{"zero_counts":512,"rad_per_count":0.0046},{"zero_counts":300,"rad_per_count":-0.005}],
          "gripper":{"channel":5,"closed_counts":300,"open_counts":700}})");
  ASSERT_EQ(c.joints.size(), 2u);
  EXPECT_DOUBLE_EQ(c.joints[1].zero_counts, 300);
  EXPECT_DOUBLE_EQ(c.joints[1].rad_per_count, -0.005);
  const std::uint16_t counts[6] = {612, 400, 0, 0, 0, 400};
  const auto s = c.to_sample(counts, 0);
  EXPECT_NEAR(s.q[0], 100 * 0.0046, 1e-12);
  EXPECT_NEAR(s.q[1], -100 * 0.005, 1e-12);  // negative rad_per_count: the pot turns the other way
  EXPECT_NEAR(s.gripper_open, 0.25, 1e-12);
  const std::uint16_t beyond[6] = {0, 0, 0, 0, 0, 900};
  EXPECT_DOUBLE_EQ(c.to_sample(beyond, 0).gripper_open, 1.0);  // clamped past open
  // Without "gripper": none.
  const auto g = ti::parse_pot_leader_calibration(R"({"joints":[{"zero_counts":0,"rad_per_count":0.001}]})");
  EXPECT_FALSE(g.gripper.has_value());
  EXPECT_FALSE(g.to_sample(counts, 0).has_gripper);
}

TEST(PotLeaderCalibration, InverseGivesBackTheAngles) {
  const auto c = ti::default_pot_leader_calibration();
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> q(-2.3, 2.3);
  for (int trial = 0; trial < 100; ++trial) {
    const double want[5] = {q(rng), q(rng), q(rng), q(rng), q(rng)};
    const auto counts = c.counts_for(want, 0.4);
    // Rounded to whole counts, as an ADC would read them: within half a count of each angle.
    std::uint16_t read[6];
    for (int i = 0; i < 6; ++i) read[i] = static_cast<std::uint16_t>(std::lround(counts[static_cast<std::size_t>(i)]));
    const auto s = c.to_sample(read, 0);
    for (int i = 0; i < 5; ++i) EXPECT_LE(std::abs(s.q[static_cast<std::size_t>(i)] - want[i]), 0.5 * c.joints[0].rad_per_count + 1e-12);
    EXPECT_NEAR(s.gripper_open, 0.4, 0.5 / 1023 + 1e-12);
  }
  const double too_far[5] = {2.5, 0, 0, 0, 0};  // 143 degrees: beyond a 270 degree pot
  EXPECT_THROW((void)c.counts_for(too_far), std::out_of_range);
  const double too_few[2] = {0, 0};
  EXPECT_THROW((void)c.counts_for(too_few), std::invalid_argument);
}

TEST(PotLeaderCalibration, RefusesABadFieldSayingWhatWasExpected) {
  auto m = refusal(R"({"joints":[{"zero_counts":"512","rad_per_count":0.0046}]})");
  EXPECT_NE(m.find("joints[0].\"zero_counts\": expected a number, got string \"512\""), std::string::npos) << m;
  m = refusal(R"({"joints":[{"zero_counts":512,"rad_per_count":0}]})");
  EXPECT_NE(m.find("joints[0].rad_per_count: expected a non-zero"), std::string::npos) << m;
  m = refusal(R"({"joints":[{"zero_counts":1500,"rad_per_count":0.004}]})");
  EXPECT_NE(m.find("zero_counts: expected ADC counts 0..1023, got 1500"), std::string::npos) << m;
  m = refusal(R"({"joints":[{"zero_counts":512}]})");
  EXPECT_NE(m.find("missing \"rad_per_count\""), std::string::npos) << m;
  m = refusal(R"({"joints":[{"zero_count":512,"rad_per_count":0.004}]})");
  EXPECT_NE(m.find("unknown key \"zero_count\""), std::string::npos) << m;
  m = refusal(R"({"joints":[{"zero_counts":512,"rad_per_count":0.004}],"gripper":{"channel":0,"closed_counts":1,"open_counts":2}})");
  EXPECT_NE(m.find("gripper.channel 0 is joint 0's pot"), std::string::npos) << m;
  m = refusal(R"({"joints":[{"zero_counts":512,"rad_per_count":0.004}],"gripper":{"channel":6,"closed_counts":1,"open_counts":2}})");
  EXPECT_NE(m.find("gripper.channel: expected 0..5 (A0..A5), got 6"), std::string::npos) << m;
  m = refusal(R"({"joints":[{"zero_counts":512,"rad_per_count":0.004}],"gripper":{"channel":5,"closed_counts":3,"open_counts":3}})");
  EXPECT_NE(m.find("closed_counts != open_counts"), std::string::npos) << m;
  m = refusal(R"({"joints":[{"zero_counts":512,"rad_per_count":0.004}],"gripper":{"channel":2.5,"closed_counts":3,"open_counts":4}})");
  EXPECT_NE(m.find("\"channel\": expected an integer 0..5, got 2.5"), std::string::npos) << m;
  m = refusal(R"({"joints": 5})");
  EXPECT_NE(m.find("expected \"joints\": an array"), std::string::npos) << m;
  m = refusal("{not json");
  EXPECT_NE(m.find("test.json: not JSON"), std::string::npos) << m;
  m = refusal("[1,2]");
  EXPECT_NE(m.find("expected a JSON object"), std::string::npos) << m;
}

TEST(PotLeaderCalibration, RefusesTheWrongNumberOfJoints) {
  auto m = refusal(R"({"joints":[]})");
  EXPECT_NE(m.find("expected 1..6 joints (one per pot, A0 up), got 0"), std::string::npos) << m;
  std::string seven = R"({"joints":[)";
  for (int i = 0; i < 7; ++i) seven += std::string(i ? "," : "") + R"({"zero_counts":512,"rad_per_count":0.004})";
  seven += "]}";
  m = refusal(seven);
  EXPECT_NE(m.find("expected 1..6 joints (one per pot, A0 up), got 7"), std::string::npos) << m;
  // Six joints leave no channel for a gripper.
  std::string six_and_gripper = R"({"joints":[)";
  for (int i = 0; i < 6; ++i) six_and_gripper += std::string(i ? "," : "") + R"({"zero_counts":512,"rad_per_count":0.004})";
  six_and_gripper += R"(],"gripper":{"channel":5,"closed_counts":0,"open_counts":1023}})";
  m = refusal(six_and_gripper);
  EXPECT_NE(m.find("gripper.channel 5 is joint 5's pot"), std::string::npos) << m;
}

TEST(PotLeaderCalibration, LoadsAFileAndNamesItInErrors) {
  const auto dir = std::filesystem::temp_directory_path() / ("telearm-potcal-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto good = dir / "good.json";
  std::ofstream(good) << R"({"joints":[{"zero_counts":500,"rad_per_count":0.003}]})";
  EXPECT_DOUBLE_EQ(ti::load_pot_leader_calibration(good.string()).joints[0].zero_counts, 500);
  const auto bad = dir / "bad.json";
  std::ofstream(bad) << R"({"joints":[{"zero_counts":500,"rad_per_count":"fast"}]})";
  try {
    (void)ti::load_pot_leader_calibration(bad.string());
    ADD_FAILURE() << "bad file accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("leader calibration '" + bad.string() + "': joints[0]"), std::string::npos) << e.what();
  }
  try {
    (void)ti::load_pot_leader_calibration((dir / "missing.json").string());
    ADD_FAILURE() << "missing file accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}
