// Calibration: the thesis default reproduces the thesis's vertical configuration, maps round
// trip, range checks refuse instead of clamping, offsets are recorded, files validate, and a
// reversed joint is detected from measured motion.
#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/station/calibration.hpp"

#include <gtest/gtest.h>

#include <unistd.h>

#include <array>
#include <filesystem>
#include <fstream>
#include <random>

namespace telearm {
namespace {

constexpr double kDeg = M_PI / 180;

TEST(Calibration, ThesisDefaultReproducesTheVerticalConfiguration) {
  for (const RobotModel& m : {thesis_6dof_model(), thesis_5dof_model()}) {
    const Calibration c = Calibration::thesis_default(m);
    // Servo angles of the vertical configuration (docs/thesis.md §2) -> joint angles -> FK: straight up.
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


// The procedure against an arm whose true map differs from the default: joint 2's servo is
// mounted the other way round with a 10 % gear ratio and another offset. The operator's
// references are where that true map puts the servo, read with up to 0.3 deg of noise.
TEST(CalibrationProcedure, RecoversAReversedScaledJointFromReferencePoses) {
  const RobotModel m = thesis_6dof_model();
  const Calibration start = Calibration::thesis_default(m);
  JointCalibration truth = start.joints[2];
  truth.sign = -start.joints[2].sign;
  truth.scale = 1.1;
  truth.offset_servo_deg = 47;
  std::mt19937 rng(20261213);
  std::uniform_real_distribution<double> noise(-0.3, 0.3);
  const auto true_servo = [&](double q_deg) { return truth.offset_servo_deg + truth.sign * truth.scale * q_deg + noise(rng); };

  CalibrationProcedure p(start);
  // One reference: only the offset moves; the sign is still the (wrong) default.
  JointCalibrationFit f = p.record(2, 0, true_servo(0));
  EXPECT_EQ(f.references, 1);
  EXPECT_FALSE(f.slope_fitted);
  EXPECT_FALSE(f.reversed);
  EXPECT_NEAR(p.calibration().servo_deg(2, 0), truth.offset_servo_deg, 0.31);
  // A second reference 30 deg away fits the line: the joint is reversed.
  f = p.record(2, -30 * kDeg, true_servo(-30));
  EXPECT_TRUE(f.slope_fitted);
  EXPECT_TRUE(f.reversed);
  EXPECT_EQ(p.calibration().joints[2].sign, truth.sign);
  f = p.record(2, 25 * kDeg, true_servo(25));
  EXPECT_EQ(f.references, 3);
  EXPECT_NEAR(p.calibration().joints[2].scale, truth.scale, 0.03);
  EXPECT_LE(f.residual_deg, 0.6);
  for (double q : {-30.0, 0.0, 25.0}) EXPECT_NEAR(p.calibration().servo_deg(2, q * kDeg), truth.offset_servo_deg + truth.sign * truth.scale * q, 0.6);
  // The other joints are untouched; the fits list every joint.
  for (int i : {0, 1, 4, 5}) EXPECT_EQ(p.calibration().joints[static_cast<size_t>(i)].offset_servo_deg, start.joints[static_cast<size_t>(i)].offset_servo_deg);
  const nlohmann::json doc = p.to_json();
  ASSERT_EQ(doc["fits"].size(), start.joints.size());
  EXPECT_EQ(doc["fits"][2]["reversed"], true);
  EXPECT_EQ(doc["references"].size(), 3u);
  p.calibration().validate(m);
}

TEST(CalibrationProcedure, RefusesAMistypedReferenceAndKeepsWhatItHad) {
  const RobotModel m = thesis_6dof_model();
  CalibrationProcedure p(Calibration::thesis_default(m));
  p.record(1, 90 * kDeg, 80);
  p.record(1, 45 * kDeg, 35);
  const Calibration before = p.calibration();
  // 0 deg typed where 60 was meant: 25 servo deg off the line.
  try {
    p.record(1, 0, 50);
    FAIL() << "expected a refusal";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("disagree"), std::string::npos) << e.what();
  }
  EXPECT_EQ(p.references().size(), 2u);
  EXPECT_EQ(p.calibration().to_json(), before.to_json());
  // Both references at one servo angle: the joint did not move, no map.
  CalibrationProcedure q(Calibration::thesis_default(m));
  q.record(1, 90 * kDeg, 80);
  EXPECT_THROW(q.record(1, 45 * kDeg, 80), std::invalid_argument);
  EXPECT_EQ(q.references().size(), 1u);
  // Recording a reference angle again replaces it; clear returns the joint to the start.
  q.record(1, 90 * kDeg, 82);
  EXPECT_EQ(q.references().size(), 1u);
  EXPECT_NEAR(q.calibration().servo_deg(1, 90 * kDeg), 82, 1e-12);
  q.clear(1);
  EXPECT_TRUE(q.references().empty());
  EXPECT_EQ(q.calibration().to_json(), Calibration::thesis_default(m).to_json());
  // Bad input names what was expected.
  EXPECT_THROW(q.record(3, 0, 90), std::invalid_argument);  // thesis-6dof's q4 has no servo
  EXPECT_THROW(q.record(7, 0, 90), std::invalid_argument);
  EXPECT_THROW(q.record(1, 0, 181), std::invalid_argument);
  EXPECT_THROW(q.record(1, std::nan(""), 90), std::invalid_argument);
}

TEST(CalibrationProcedure, SavesAtomicallyKeepingTheOldFile) {
  const RobotModel m = thesis_6dof_model();
  const std::string dir = ::testing::TempDir() + "telearm_calib_save_" + std::to_string(::getpid());
  const std::string path = dir + "/sub/cal.json";
  Calibration c = Calibration::thesis_default(m);
  save_calibration(c, path);
  c.record_offset(0, 0, 91);
  save_calibration(c, path);
  std::ifstream now(path), old(path + ".bak");
  ASSERT_TRUE(now && old);
  EXPECT_EQ(Calibration::from_json(nlohmann::json::parse(now)).to_json(), c.to_json());
  EXPECT_EQ(Calibration::from_json(nlohmann::json::parse(old)).to_json(), Calibration::thesis_default(m).to_json());
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  EXPECT_THROW(save_calibration(c, "/proc/telearm-cannot-write/cal.json"), std::runtime_error);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace telearm
