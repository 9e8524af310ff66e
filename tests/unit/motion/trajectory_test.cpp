// Trajectories: every limit checked at every sample, endpoints exact, durations minimal, joints
// synchronised, task lines straight, SQUAD through its waypoints with continuous angular velocity.
#include "telearm/kinematics/rotation.hpp"
#include "telearm/motion/trajectory.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace telearm::motion {
namespace {

TEST(TrapezoidProfile, MinimalDurationAndLimitsHold) {
  std::mt19937_64 rng(41);
  std::uniform_real_distribution<double> d(0.01, 10), v(0.1, 5), a(0.1, 20);
  for (int k = 0; k < 2000; ++k) {
    const double dist = d(rng), vm = v(rng), am = a(rng);
    TrapezoidProfile p(dist, vm, am);
    const double expected = dist >= vm * vm / am ? dist / vm + vm / am : 2 * std::sqrt(dist / am);
    ASSERT_NEAR(p.duration(), expected, 1e-12);
    double s, sv, sa, prev_s = 0;
    for (int i = 0; i <= 400; ++i) {
      p.sample(p.duration() * i / 400.0, s, sv, sa);
      ASSERT_LE(std::abs(sv), vm * (1 + 1e-12));
      ASSERT_LE(std::abs(sa), am * (1 + 1e-12));
      ASSERT_GE(s, prev_s - 1e-12);  // never goes backwards
      prev_s = s;
    }
    p.sample(p.duration(), s, sv, sa);
    ASSERT_EQ(s, dist);
    ASSERT_NEAR(sv, 0, 1e-9);
    // Stretched: same distance, later, still within the limits.
    p.stretch_to(p.duration() * 1.7);
    for (int i = 0; i <= 100; ++i) {
      p.sample(p.duration() * i / 100.0, s, sv, sa);
      ASSERT_LE(std::abs(sv), vm);
      ASSERT_LE(std::abs(sa), am);
    }
    p.sample(p.duration(), s, sv, sa);
    ASSERT_EQ(s, dist);
  }
  EXPECT_THROW(TrapezoidProfile(-1, 1, 1), std::invalid_argument);
  EXPECT_THROW(TrapezoidProfile(1, 0, 1), std::invalid_argument);
  EXPECT_THROW(TrapezoidProfile(1, 1, std::nan("")), std::invalid_argument);
}

void check_joint_move(Profile profile) {
  std::mt19937_64 rng(profile == Profile::trapezoidal ? 42 : 43);
  std::uniform_real_distribution<double> q(-3, 3), v(0.2, 3), a(0.5, 10);
  for (int k = 0; k < 300; ++k) {
    Eigen::VectorXd q0(6), q1(6), vm(6), am(6);
    for (int i = 0; i < 6; ++i) {
      q0[i] = q(rng);
      q1[i] = k % 10 == 0 && i == 2 ? q0[i] : q(rng);  // some joints do not move
      vm[i] = v(rng);
      am[i] = a(rng);
    }
    const JointMove m(q0, q1, vm, am, profile);
    Eigen::VectorXd qs(6), qd(6), qdd(6);
    double peak_ratio = 0;
    for (int s = 0; s <= 1000; ++s) {
      m.sample(m.duration() * s / 1000.0, qs, qd, qdd);
      for (int i = 0; i < 6; ++i) {
        ASSERT_LE(std::abs(qd[i]), vm[i] * (1 + 1e-9)) << "joint " << i;
        ASSERT_LE(std::abs(qdd[i]), am[i] * (1 + 1e-9)) << "joint " << i;
        peak_ratio = std::max({peak_ratio, std::abs(qd[i]) / vm[i], std::abs(qdd[i]) / am[i]});
        // Synchronised: every joint is at the same fraction of its own move.
        const double frac = (qs[i] - q0[i]) / (q1[i] - q0[i]);
        const double frac0 = (qs[0] - q0[0]) / (q1[0] - q0[0]);
        if (q1[i] != q0[i]) {
          ASSERT_NEAR(frac, frac0, 1e-9);
        }
      }
    }
    // Minimal: some limit is (nearly) reached, otherwise the move could be faster.
    EXPECT_GT(peak_ratio, 0.98);
    m.sample(m.duration(), qs, qd, qdd);
    ASSERT_LT((qs - q1).norm(), 1e-12);
    ASSERT_LT(qd.norm(), 1e-9);
    m.sample(0, qs, qd, qdd);
    ASSERT_LT((qs - q0).norm(), 1e-12);
    ASSERT_LT(qd.norm(), 1e-12);
  }
}

TEST(JointMove, TrapezoidalSynchronisedWithinLimits) { check_joint_move(Profile::trapezoidal); }
TEST(JointMove, QuinticSynchronisedWithinLimits) { check_joint_move(Profile::quintic); }

TEST(JointMove, RejectsBadInput) {
  Eigen::VectorXd a = Eigen::VectorXd::Ones(3), b = Eigen::VectorXd::Ones(2);
  EXPECT_THROW(JointMove(a, b, a, a), std::invalid_argument);
  Eigen::VectorXd bad = a;
  bad[1] = std::nan("");
  EXPECT_THROW(JointMove(a, bad, a, a), std::invalid_argument);
  EXPECT_THROW(JointMove(a, a, -a, a), std::invalid_argument);
}

TEST(TaskLine, StraightWithSlerpAndWithinSpeedLimits) {
  std::mt19937_64 rng(44);
  std::normal_distribution<double> n(0, 1);
  for (int k = 0; k < 200; ++k) {
    Eigen::Isometry3d A = Eigen::Isometry3d::Identity(), B = Eigen::Isometry3d::Identity();
    A.translation() = 100 * Eigen::Vector3d(n(rng), n(rng), n(rng));
    B.translation() = 100 * Eigen::Vector3d(n(rng), n(rng), n(rng));
    A.linear() = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
    B.linear() = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
    const double vmax = 50, amax = 200, wmax = 1.0, alpha = 4.0;
    const TaskLine line(A, B, vmax, amax, wmax, alpha);
    const Eigen::Vector3d dir = (B.translation() - A.translation()).normalized();
    const double dt = line.duration() / 2000;
    Eigen::Isometry3d prev = line.sample(0);
    EXPECT_TRUE(prev.isApprox(A, 1e-12));
    for (int s = 1; s <= 2000; ++s) {
      const Eigen::Isometry3d T = line.sample(s * dt);
      const Eigen::Vector3d off = T.translation() - A.translation();
      ASSERT_LT((off - off.dot(dir) * dir).norm(), 1e-9);  // on the line
      ASSERT_LE((T.translation() - prev.translation()).norm() / dt, vmax * (1 + 1e-6));
      ASSERT_LE(rotation_distance_rad(prev.linear(), T.linear()) / dt, wmax * (1 + 1e-6));
      prev = T;
    }
    EXPECT_LT((prev.translation() - B.translation()).norm(), 1e-9);
    EXPECT_LT(rotation_distance_rad(prev.linear(), B.linear()), 1e-7);
  }
}

TEST(SquadPath, PassesWaypointsWithContinuousAngularVelocity) {
  std::mt19937_64 rng(45);
  std::normal_distribution<double> n(0, 1);
  for (int k = 0; k < 50; ++k) {
    std::vector<Eigen::Quaterniond> w;
    Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
    for (int i = 0; i < 5; ++i) {
      w.push_back(q);
      q = q * Eigen::Quaterniond(Eigen::AngleAxisd(0.6, Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized()));
    }
    const SquadPath path(w);
    for (int i = 0; i < 5; ++i) ASSERT_LT(path.sample(i).angularDistance(w[static_cast<size_t>(i)]), 1e-9);
    // Angular velocity (finite differences) just before and just after each interior waypoint.
    const double h = 1e-5;
    auto omega = [&](double u) {
      const Eigen::Quaterniond a = path.sample(u - h), b = path.sample(u + h);
      const Eigen::AngleAxisd d(a.conjugate() * b);
      return Eigen::Vector3d(d.axis() * d.angle() / (2 * h));
    };
    for (int i = 1; i < 4; ++i) {
      const Eigen::Vector3d before = omega(i - 10 * h), after = omega(i + 10 * h);
      ASSERT_LT((before - after).norm(), 1e-3 * (1 + before.norm())) << "waypoint " << i;
    }
    for (double u = 0; u <= 4; u += 0.01) ASSERT_NEAR(path.sample(u).norm(), 1.0, 1e-12);
  }
  EXPECT_THROW(SquadPath({Eigen::Quaterniond::Identity()}), std::invalid_argument);
}

TEST(SquadPath, SlerpHasTheKinkSquadRemoves) {
  // The reason SQUAD exists: piecewise SLERP's angular velocity jumps at a waypoint.
  std::vector<Eigen::Quaterniond> w = {Eigen::Quaterniond::Identity(),
                                       Eigen::Quaterniond(Eigen::AngleAxisd(0.8, Eigen::Vector3d::UnitZ())),
                                       Eigen::Quaterniond(Eigen::AngleAxisd(0.8, Eigen::Vector3d::UnitZ())) *
                                           Eigen::Quaterniond(Eigen::AngleAxisd(0.8, Eigen::Vector3d::UnitX()))};
  const double h = 1e-4;
  auto slerp_omega = [&](double u) {
    auto at = [&](double x) { return x < 1 ? telearm::slerp(w[0], w[1], x) : telearm::slerp(w[1], w[2], x - 1); };
    const Eigen::AngleAxisd d(at(u - h).conjugate() * at(u + h));
    return Eigen::Vector3d(d.axis() * d.angle() / (2 * h));
  };
  EXPECT_GT((slerp_omega(1 - 10 * h) - slerp_omega(1 + 10 * h)).norm(), 0.5);
}

}  // namespace
}  // namespace telearm::motion
