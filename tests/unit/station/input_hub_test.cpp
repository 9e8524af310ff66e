// The input hub's gate (station/input_hub.hpp): what a device may hand the station. Samples that
// are not numbers, or that move faster than a hand can move a leader or turn an IMU, are refused
// as device errors, and a refused jump leaves the last sample taken as the newest. The clock is
// the test's, so the intervals are exact; the expected verdicts come from the speed limits'
// definition (distance over interval, the interval floored), not from the hub's code.
#include "telearm/station/input_hub.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

namespace telearm::station {
namespace {

class Hub : public ::testing::Test {
 protected:
  double now = 0;
  InputHub hub{[this] { return now; }};

  input::JointSample joints(std::initializer_list<double> q) {
    input::JointSample s;
    for (double v : q) s.q[static_cast<std::size_t>(s.count++)] = v;
    return s;
  }
  static input::OrientationSample about_z(double rad) {
    input::OrientationSample s;
    s.q_ref_device = Eigen::Quaterniond(Eigen::AngleAxisd(rad, Eigen::Vector3d::UnitZ()));
    return s;
  }
  std::string last_error() { return hub.info(InputSource::leader).last_device_error; }
};

TEST_F(Hub, ALeaderJointFasterThanAHandIsRefusedAndTheLastSampleTakenStays) {
  hub.publish(InputSource::leader, joints({0.1, 0.2, 0.3}));
  now = 0.005;  // the leader firmware's period
  hub.publish(InputSource::leader, joints({0.1, 0.2 + 1.2, 0.3}));  // a wiper losing contact: 69 deg in 5 ms
  SourceSample s = hub.latest(InputSource::leader);
  EXPECT_EQ(s.count, 1u);
  EXPECT_DOUBLE_EQ(s.q.q[1], 0.2);
  EXPECT_DOUBLE_EQ(s.t_s, 0.0) << "a refused sample is not fresh";
  EXPECT_EQ(s.jumps, 1u);
  EXPECT_EQ(s.jump_joint, 1);
  EXPECT_NEAR(s.jump_rad, 1.2, 1e-12);
  EXPECT_NEAR(s.jump_dt_s, 0.005, 1e-12);
  EXPECT_EQ(hub.info(InputSource::leader).device_errors, 1u);
  EXPECT_NE(last_error().find("the leader's joint 1 jumped 68.8 deg in 5 ms"), std::string::npos) << last_error();

  // It stays there: compared with the last sample taken, the jump is allowed only once the
  // interval makes it a hand's speed (1.2 rad at 15 rad/s: 80 ms).
  now = 0.075;
  hub.publish(InputSource::leader, joints({0.1, 1.4, 0.3}));
  EXPECT_EQ(hub.latest(InputSource::leader).jumps, 2u);
  now = 0.081;
  hub.publish(InputSource::leader, joints({0.1, 1.4, 0.3}));
  s = hub.latest(InputSource::leader);
  EXPECT_EQ(s.jumps, 2u);
  EXPECT_EQ(s.count, 2u);
  EXPECT_DOUBLE_EQ(s.q.q[1], 1.4);
}

TEST_F(Hub, SeededHandSpeedsAreTakenAndFasterOnesRefused) {
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> dt_s(0.001, 0.05), frac(0.0, 0.98), sign(-1, 1);
  std::vector<double> q(6, 0.0);
  input::JointSample s;
  s.count = 6;
  hub.publish(InputSource::leader, s);
  std::uint64_t taken = 1, refused = 0;
  for (int k = 0; k < 2000; ++k) {
    const double dt = dt_s(rng);
    const double allowed = kMaxJointSpeedRadS * std::max(dt, kJumpMinIntervalS);
    const bool jump = k % 5 == 0;
    const std::size_t j = static_cast<std::size_t>(k % 6);
    const double step = jump ? allowed * (1.05 + frac(rng)) : allowed * frac(rng);
    now += dt;
    input::JointSample n = s;
    for (std::size_t i = 0; i < 6; ++i) n.q[i] = q[i] + (i == j ? (sign(rng) < 0 ? -step : step) : 0);
    hub.publish(InputSource::leader, n);
    if (jump) {
      ++refused;
      now -= dt;  // the next interval counts from the last sample taken (the hub's clock is ours)
    } else {
      ++taken;
      for (std::size_t i = 0; i < 6; ++i) q[i] = n.q[i];
    }
    const SourceSample got = hub.latest(InputSource::leader);
    ASSERT_EQ(got.count, taken) << "k=" << k;
    ASSERT_EQ(got.jumps, refused) << "k=" << k;
    for (std::size_t i = 0; i < 6; ++i) ASSERT_DOUBLE_EQ(got.q.q[i], q[i]) << "k=" << k;
  }
}

TEST_F(Hub, SamplesArrivingTogetherAreJudgedOverTheFlooredInterval) {
  const double floor_rad = kMaxJointSpeedRadS * kJumpMinIntervalS;  // 0.15 rad
  hub.publish(InputSource::leader, joints({0.0}));
  hub.publish(InputSource::leader, joints({0.9 * floor_rad}));  // the same instant, within the floor
  EXPECT_EQ(hub.latest(InputSource::leader).count, 2u);
  hub.publish(InputSource::leader, joints({2.0 * floor_rad}));  // 1.1 x the floor: refused
  EXPECT_EQ(hub.latest(InputSource::leader).jumps, 1u);
}

TEST_F(Hub, SamplesThatAreNotNumbersAreRefusedSayingWhatCame) {
  auto s = joints({0.1, std::numeric_limits<double>::quiet_NaN()});
  hub.publish(InputSource::leader, s);
  EXPECT_EQ(hub.latest(InputSource::leader).count, 0u);
  EXPECT_NE(last_error().find("joint 1 = nan (expected a finite angle in rad)"), std::string::npos) << last_error();
  s = joints({0.1});
  s.has_gripper = true;
  s.gripper_open = std::numeric_limits<double>::infinity();
  hub.publish(InputSource::leader, s);
  EXPECT_NE(last_error().find("gripper opening of inf"), std::string::npos) << last_error();
  s = joints({});
  s.count = kMaxDof + 1;
  hub.publish(InputSource::leader, s);
  EXPECT_NE(last_error().find("has " + std::to_string(kMaxDof + 1) + " joints (expected 0.." + std::to_string(kMaxDof) + ")"), std::string::npos)
      << last_error();
  EXPECT_EQ(hub.info(InputSource::leader).device_errors, 3u);
  EXPECT_EQ(hub.latest(InputSource::leader).count, 0u);

  input::OrientationSample o;
  o.q_ref_device = Eigen::Quaterniond(0, 0, 0, 0);
  hub.publish(InputSource::imu, o);
  o.q_ref_device = Eigen::Quaterniond(std::numeric_limits<double>::quiet_NaN(), 0, 0, 0);
  hub.publish(InputSource::imu, o);
  EXPECT_EQ(hub.latest(InputSource::imu).count, 0u);
  EXPECT_EQ(hub.info(InputSource::imu).device_errors, 2u);
  EXPECT_NE(hub.info(InputSource::imu).last_device_error.find("is not a rotation (expected a unit quaternion)"), std::string::npos);
}

TEST_F(Hub, AnOrientationThatTurnsFasterThanAHandIsRefused) {
  hub.publish(InputSource::imu, about_z(0.0));
  now = 0.020;  // an AHRS at 50 Hz: 0.4 rad allowed
  hub.publish(InputSource::imu, about_z(0.39));
  EXPECT_EQ(hub.latest(InputSource::imu).count, 2u);
  now = 0.040;
  hub.publish(InputSource::imu, about_z(0.39 + 0.5));  // a heading re-aligned by 29 deg
  SourceSample s = hub.latest(InputSource::imu);
  EXPECT_EQ(s.count, 2u);
  EXPECT_EQ(s.jumps, 1u);
  EXPECT_EQ(s.jump_joint, -1);
  EXPECT_NEAR(s.jump_rad, 0.5, 1e-9);
  EXPECT_NEAR(Eigen::Quaterniond(s.wxyz[0], s.wxyz[1], s.wxyz[2], s.wxyz[3]).angularDistance(Eigen::Quaterniond(about_z(0.39).q_ref_device)), 0, 1e-12);
  EXPECT_NE(hub.info(InputSource::imu).last_device_error.find("the imu turned 28.6 deg in 20 ms"), std::string::npos)
      << hub.info(InputSource::imu).last_device_error;
  // The short way round: -179 deg to +179 deg about z is 2 deg.
  now = 1.0;
  hub.publish(InputSource::imu, about_z(-179 * M_PI / 180));
  now = 1.005;
  hub.publish(InputSource::imu, about_z(179 * M_PI / 180));
  EXPECT_EQ(hub.latest(InputSource::imu).jumps, 1u);
  EXPECT_EQ(hub.latest(InputSource::imu).count, 4u);
}

}  // namespace
}  // namespace telearm::station
