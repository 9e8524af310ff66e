// Orientation conventions: atan2 Z-Y'-X'' round trips and gimbal lock, the thesis's node-line
// method against it, the approach convention, SLERP properties.
#include "telearm/kinematics/rotation.hpp"

#include <gtest/gtest.h>

#include <random>

namespace telearm {
namespace {

Eigen::Matrix3d random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0, 1);
  return Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
}

TEST(Zyx, IsRzRyRx) {
  const ZyxAngles a{0.3, -0.4, 1.1};
  const Eigen::Matrix3d expected = (Eigen::AngleAxisd(a.yaw_rad, Eigen::Vector3d::UnitZ()) *
                                    Eigen::AngleAxisd(a.pitch_rad, Eigen::Vector3d::UnitY()) *
                                    Eigen::AngleAxisd(a.roll_rad, Eigen::Vector3d::UnitX())).toRotationMatrix();
  EXPECT_LT((rotation_from_zyx(a) - expected).cwiseAbs().maxCoeff(), 1e-15);
}

TEST(Zyx, RoundTripOverRandomRotations) {
  std::mt19937_64 rng(5);
  for (int k = 0; k < 100000; ++k) {
    const Eigen::Matrix3d R = random_rotation(rng);
    const ZyxAngles a = zyx_from_rotation(R);
    ASSERT_LE(std::abs(a.pitch_rad), M_PI / 2);
    ASSERT_LT(rotation_distance_rad(R, rotation_from_zyx(a)), 1e-12);
  }
}

TEST(Zyx, GimbalLockIsFiniteAndExact) {
  for (double pitch : {M_PI / 2, -M_PI / 2}) {
    for (double yaw : {-2.0, 0.0, 0.7}) {
      const Eigen::Matrix3d R = rotation_from_zyx({yaw, pitch, 0.4});
      const ZyxAngles a = zyx_from_rotation(R);
      EXPECT_TRUE(std::isfinite(a.yaw_rad) && std::isfinite(a.roll_rad));
      EXPECT_EQ(a.roll_rad, 0.0);
      EXPECT_LT(rotation_distance_rad(R, rotation_from_zyx(a)), 1e-12);
    }
  }
}

TEST(NodeLine, AgreesWithAtan2AwayFromGimbalLock) {
  std::mt19937_64 rng(6);
  int checked = 0;
  for (int k = 0; k < 50000; ++k) {
    const Eigen::Matrix3d R = random_rotation(rng);
    const ZyxAngles ref = zyx_from_rotation(R);
    if (std::abs(ref.pitch_rad) > M_PI / 2 - 1e-3) continue;
    const ZyxAngles nl = zyx_node_line(R);
    // acos loses digits near 0 and pi; 1e-6 rad is what the geometric method can give.
    ASSERT_NEAR(wrap_to_pi(nl.yaw_rad - ref.yaw_rad), 0, 1e-6);
    ASSERT_NEAR(nl.pitch_rad, ref.pitch_rad, 1e-6);
    ASSERT_NEAR(wrap_to_pi(nl.roll_rad - ref.roll_rad), 0, 1e-6);
    ++checked;
  }
  EXPECT_GT(checked, 49000);
}

TEST(ApproachConvention, YawPitchDescribeTheApproachVector) {
  std::mt19937_64 rng(7);
  for (int k = 0; k < 10000; ++k) {
    const Eigen::Matrix3d R = random_rotation(rng);
    const ZyxAngles a = approach_angles_from_rotation(R);
    const Eigen::Vector3d approach(std::cos(a.pitch_rad) * std::cos(a.yaw_rad),
                                   std::cos(a.pitch_rad) * std::sin(a.yaw_rad), std::sin(a.pitch_rad));
    ASSERT_LT((approach - R.col(2)).norm(), 1e-12);
    ASSERT_LT(rotation_distance_rad(R, rotation_from_approach_angles(a)), 1e-12);
  }
}

TEST(Slerp, EndpointsUnitNormConstantRateShortestArc) {
  std::mt19937_64 rng(8);
  for (int k = 0; k < 1000; ++k) {
    const Eigen::Quaterniond q0(random_rotation(rng)), q1(random_rotation(rng));
    const double total = q0.angularDistance(q1);
    EXPECT_LT(slerp(q0, q1, 0).angularDistance(q0), 1e-12);
    EXPECT_LT(slerp(q0, q1, 1).angularDistance(q1), 1e-7);
    EXPECT_LE(total, M_PI + 1e-12);
    for (double t : {0.1, 0.25, 0.5, 0.9}) {
      const Eigen::Quaterniond q = slerp(q0, q1, t);
      ASSERT_NEAR(q.norm(), 1.0, 1e-14);
      ASSERT_NEAR(q0.angularDistance(q), t * total, 1e-9);
      ASSERT_NEAR(q.angularDistance(q1), (1 - t) * total, 1e-9);
    }
    // -q1 is the same rotation: the path must not change.
    Eigen::Quaterniond neg = q1;
    neg.coeffs() = -neg.coeffs();
    ASSERT_LT(slerp(q0, neg, 0.5).angularDistance(slerp(q0, q1, 0.5)), 1e-9);
  }
}

TEST(RotationDistance, SmallAnglesStayAccurate) {
  const Eigen::Matrix3d R = Eigen::AngleAxisd(1e-10, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  EXPECT_NEAR(rotation_distance_rad(Eigen::Matrix3d::Identity(), R), 1e-10, 1e-20);
  EXPECT_NEAR(wrap_to_pi(3 * M_PI), M_PI, 1e-12);
  EXPECT_NEAR(wrap_to_pi(-M_PI), M_PI, 1e-12);
}

}  // namespace
}  // namespace telearm
