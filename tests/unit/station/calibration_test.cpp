// Calibration: the thesis default reproduces the thesis's vertical configuration, maps round
// trip, range checks refuse instead of clamping, offsets are recorded, files validate, and a
// reversed joint is detected from measured motion.
#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/station/calibration.hpp"

#include <gtest/gtest.h>

#include <array>
#include <random>

namespace telearm {
namespace {

constexpr double kDeg = M_PI / 180;

TEST(Calibration, ThesisDefaultReproducesTheVerticalConfiguration) {
  for (const RobotModel& m : {thesis_6dof_model(), thesis_5dof_model()}) {
    const Calibration c = Calibration::thesis_default(m);
    // Servo angles of the vertical configuration (SPEC §2) -> joint angles -> FK: straight up.
    const std::array<double, 5> vertical_servo{80, 80, 38, 105, 68};
    std::vector<double> q(static_cast<size_t>(m.dof()), 0.0);
    for (int i = 0, s = 0; i < m.dof(); ++i) {
      if (c.joints[static_cast<size_t>(i)].servo_channel < 0) continue;
      EXPECT_EQ(c.joints[static_cast<size_t>(i)].servo_channel, s);
      q[static_cast<size_t>(i)] = c.joint_rad(i, vertical_servo[static_cast<size_t>(s++)]);
    }
    const Eigen::Isometry3d T = tool_pose(m, q);
    EXPECT_LT((T.translation() - Eigen::Vector3d(0, 0, 400.2)).norm(), 1e-9) << m.name();
    EXPECT_LT((T.linear().col(2) - Eigen::Vector3d::UnitZ()).norm(), 1e-12);
  }
}

TEST(Calibration, MapsRoundTripAndPulsesFollowTheServoMap) {
  const RobotModel m = thesis_5dof_model();
  Calibration c = Calibration::thesis_default(m);
  c.joints[2].sign = -1;
  c.joints[3].scale = 1.25;
  std::mt19937_64 rng(61);
  std::uniform_real_distribution<double> u(-M_PI, M_PI);
  for (int k = 0; k < 1000; ++k)
    for (int i = 0; i < 5; ++i) {
      const double q = u(rng);
      ASSERT_NEAR(c.joint_rad(i, c.servo_deg(i, q)), q, 1e-12);
    }
  EXPECT_DOUBLE_EQ(c.pulse_us(0), 544);
  EXPECT_DOUBLE_EQ(c.pulse_us(180), 2400);
  EXPECT_NEAR(c.servo_deg_from_pulse(c.pulse_us(37.5)), 37.5, 1e-12);
  double lo, hi;
  c.joint_range_rad(2, lo, hi);
  EXPECT_LT(lo, hi);
  EXPECT_NEAR(c.servo_deg(2, lo), 180, 1e-9);  // sign -1: the low joint end is servo 180
}

TEST(Calibration, OutOfServoRangeIsRefusedNotClamped) {
  const RobotModel m = thesis_5dof_model();
  const Calibration c = Calibration::thesis_default(m);
  std::array<double, 6> pulses{1500, 1500, 1500, 1500, 1500, 1500};
  const std::array<double, 5> ok{0, 90 * kDeg, 0, 90 * kDeg, 0};
  ASSERT_TRUE(c.pulses_from_joints(ok, pulses, 1000));
  EXPECT_NEAR(pulses[0], c.pulse_us(80), 1e-9);
  EXPECT_NEAR(pulses[5], 1000, 1e-12);  // gripper channel
  const std::array<double, 6> before = pulses;
  const std::array<double, 5> bad{0, 90 * kDeg, -60 * kDeg, 90 * kDeg, 0};  // elbow servo at -22 deg
  EXPECT_FALSE(c.pulses_from_joints(bad, pulses, 1000));
  EXPECT_EQ(pulses, before);
}

TEST(Calibration, RecordOffsetReproducesTheReferencePair) {
  const RobotModel m = thesis_6dof_model();
  Calibration c = Calibration::thesis_default(m);
  c.record_offset(1, 90 * kDeg, 83.5);  // shoulder jogged to vertical read servo 83.5
  EXPECT_NEAR(c.servo_deg(1, 90 * kDeg), 83.5, 1e-12);
  EXPECT_THROW(c.record_offset(9, 0, 0), std::invalid_argument);
}

TEST(Calibration, FileRoundTripAndValidation) {
  const RobotModel m = thesis_6dof_model();
  const Calibration c = Calibration::thesis_default(m);
  const Calibration back = Calibration::from_json(c.to_json());
  EXPECT_NO_THROW(back.validate(m));
  for (int i = 0; i < 6; ++i) EXPECT_DOUBLE_EQ(back.servo_deg(i, 0.3), c.servo_deg(i, 0.3));
  auto message = [&](nlohmann::json doc) {
    try {
      Calibration::from_json(doc).validate(m);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  auto doc = c.to_json();
  doc["joints"][1]["sign"] = 2;
  EXPECT_NE(message(doc).find("sign must be +1 or -1"), std::string::npos) << message(doc);
  doc = c.to_json();
  doc["joints"][2]["servo_channel"] = 0;
  EXPECT_NE(message(doc).find("used twice"), std::string::npos) << message(doc);
  doc = c.to_json();
  doc["joints"][0]["offset"] = 1;
  EXPECT_NE(message(doc).find("unknown key 'offset'"), std::string::npos) << message(doc);
  doc = c.to_json();
  doc["joints"].erase(0);
  EXPECT_NE(message(doc).find("expected 6 joints"), std::string::npos) << message(doc);
  EXPECT_THROW(Calibration::thesis_default(RobotModel::from_dh("one", DhConvention::standard,
                                                               {{"j", JointType::revolute, {}, -1, 1, 0, 0, 0}})),
               std::invalid_argument);
}

TEST(Calibration, DetectsAReversedJointFromMeasuredMotion) {
  std::mt19937_64 rng(62);
  std::uniform_real_distribution<double> step(-10, 10);
  std::normal_distribution<double> noise(0, 0.3);
  std::vector<double> cmd, meas_ok, meas_rev;
  for (int k = 0; k < 20; ++k) {
    const double s = step(rng);
    cmd.push_back(s);
    meas_ok.push_back(s + noise(rng));
    meas_rev.push_back(-s + noise(rng));
  }
  EXPECT_EQ(detect_reversed_joint(cmd, meas_ok, 1.0), std::optional<bool>(false));
  EXPECT_EQ(detect_reversed_joint(cmd, meas_rev, 1.0), std::optional<bool>(true));
  const std::vector<double> tiny{0.1, -0.2, 0.1};
  EXPECT_EQ(detect_reversed_joint(tiny, tiny, 1.0), std::nullopt);
}

}  // namespace
}  // namespace telearm
