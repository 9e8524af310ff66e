// Virtual fixtures and coupling: the point version of the thesis obstacle experiment (an
// operator path straight through a keep-out sphere), equality fixtures, capsule distances
// against brute force, and the grasp coupling error.
#include "telearm/kinematics/rotation.hpp"
#include "telearm/motion/coupling.hpp"
#include "telearm/motion/fixtures.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace telearm::motion {
namespace {

Eigen::Vector3d random_vec(std::mt19937_64& rng, double scale) {
  std::normal_distribution<double> n(0, 1);
  return scale * Eigen::Vector3d(n(rng), n(rng), n(rng));
}

TEST(Fixtures, PlaneAndLineHoldUnderArbitraryInput) {
  std::mt19937_64 rng(51);
  for (int k = 0; k < 10000; ++k) {
    const PlaneFixture plane{random_vec(rng, 100), random_vec(rng, 1).normalized()};
    const Eigen::Vector3d from = plane.point + 0 * plane.normal;
    const auto r = apply_fixtures({plane}, from, random_vec(rng, 500));
    ASSERT_LT(std::abs((r.position - plane.point).dot(plane.normal)), 1e-9);
    const LineFixture line{random_vec(rng, 100), random_vec(rng, 1).normalized()};
    const auto l = apply_fixtures({line}, line.point, random_vec(rng, 500));
    const Eigen::Vector3d off = l.position - line.point;
    ASSERT_LT((off - off.dot(line.direction) * line.direction).norm(), 1e-9);
  }
}

TEST(Fixtures, KeepInBoxClamps) {
  const KeepInBox box{Eigen::Vector3d(-10, -20, 0), Eigen::Vector3d(10, 20, 30)};
  std::mt19937_64 rng(52);
  for (int k = 0; k < 1000; ++k) {
    const auto r = apply_fixtures({box}, Eigen::Vector3d(0, 0, 10), random_vec(rng, 50));
    ASSERT_TRUE((r.position.array() >= box.min.array()).all() && (r.position.array() <= box.max.array()).all());
  }
}

// Thesis experiment 4.2, point version: the operator drags straight through the sphere in small
// steps; the commanded point stays outside, never jumps, and gets past the obstacle.
TEST(Fixtures, KeepOutSphereSlidesAroundNeverThroughNeverJumps) {
  std::mt19937_64 rng(53);
  for (int k = 0; k < 500; ++k) {
    const KeepOutSphere s{random_vec(rng, 50), 20 + 30 * std::uniform_real_distribution<double>(0, 1)(rng)};
    // A straight path through the sphere, offset a little from the centre (or exactly through it).
    const Eigen::Vector3d dir = random_vec(rng, 1).normalized();
    Eigen::Vector3d offset = (k % 5 == 0) ? Eigen::Vector3d::Zero() : Eigen::Vector3d(random_vec(rng, 0.3 * s.radius));
    if (offset.norm() > 0.8 * s.radius) offset *= 0.8 * s.radius / offset.norm();  // the path must cross the sphere
    const Eigen::Vector3d start = s.center + offset - 3 * s.radius * dir, end = s.center + offset + 3 * s.radius * dir;
    Eigen::Vector3d cmd = start;
    const int steps = 600;
    const double step_len = (end - start).norm() / steps;
    bool was_blocked = false;
    for (int i = 1; i <= steps; ++i) {
      const Eigen::Vector3d target = start + (end - start) * (static_cast<double>(i) / steps);
      const auto r = apply_fixtures({s}, cmd, target);
      ASSERT_GE((r.position - s.center).norm(), s.radius - 1e-6) << "k=" << k << " step " << i;
      // No jump: the commanded point moves at most as far as the input asked for.
      ASSERT_LE((r.position - cmd).norm(), (target - cmd).norm() + 1e-9) << "k=" << k << " step " << i;
      was_blocked |= r.blocked;
      cmd = r.position;
    }
    EXPECT_TRUE(was_blocked);
    // Keep dragging toward the end point: the commanded point slides around and reaches it.
    for (int i = 0; i < 4000 && (cmd - end).norm() > 1e-6; ++i) cmd = apply_fixtures({s}, cmd, cmd + (end - cmd).normalized() * std::min(step_len, (end - cmd).norm())).position;
    if (offset.norm() > 0) {
      EXPECT_LT((cmd - end).norm(), 1e-3) << "k=" << k;
    }
    EXPECT_GE((cmd - s.center).norm(), s.radius - 1e-6);
  }
}

TEST(Fixtures, KeepOutSpherePlacedOverTheToolNeverJumpsOut) {
  const KeepOutSphere s{Eigen::Vector3d::Zero(), 30};
  const Eigen::Vector3d inside(5, 0, 0);
  auto r = apply_fixtures({s}, inside, Eigen::Vector3d(0, 0, 0));  // deeper: refused
  EXPECT_NEAR(r.position.norm(), 5, 1e-12);
  r = apply_fixtures({s}, inside, Eigen::Vector3d(6, 0, 0));  // outward: allowed, no jump
  EXPECT_NEAR(r.position.x(), 6, 1e-12);
}

TEST(Fixtures, KeepOutBoxNeverEntered) {
  std::mt19937_64 rng(54);
  const KeepOutBox box{Eigen::Vector3d(-20, -20, -20), Eigen::Vector3d(20, 20, 20)};
  for (int k = 0; k < 300; ++k) {
    const Eigen::Vector3d dir = random_vec(rng, 1).normalized();
    const Eigen::Vector3d start = -80 * dir + random_vec(rng, 5), end = 80 * dir + random_vec(rng, 5);
    Eigen::Vector3d cmd = start;
    for (int i = 1; i <= 400; ++i) {
      const Eigen::Vector3d target = start + (end - start) * (i / 400.0);
      const auto r = apply_fixtures({box}, cmd, target);
      const bool inside = (r.position.array() > box.min.array() + 1e-9).all() && (r.position.array() < box.max.array() - 1e-9).all();
      ASSERT_FALSE(inside) << "k=" << k << " step " << i;
      ASSERT_LE((r.position - cmd).norm(), (target - cmd).norm() + 1e-9);
      cmd = r.position;
    }
  }
}

TEST(Fixtures, RejectsBadDefinitions) {
  EXPECT_THROW(validate(KeepOutSphere{Eigen::Vector3d::Zero(), -1}), std::invalid_argument);
  EXPECT_THROW(validate(PlaneFixture{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()}), std::invalid_argument);
  EXPECT_THROW(validate(KeepInBox{Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 1, 1)}), std::invalid_argument);
  EXPECT_THROW(validate(LineFixture{Eigen::Vector3d(NAN, 0, 0), Eigen::Vector3d::UnitX()}), std::invalid_argument);
  EXPECT_NO_THROW(validate(KeepOutBox{Eigen::Vector3d::Zero(), Eigen::Vector3d::Ones()}));
}

TEST(CapsuleDistances, MatchBruteForce) {
  std::mt19937_64 rng(55);
  for (int k = 0; k < 1000; ++k) {
    const Eigen::Vector3d a = random_vec(rng, 50), b = random_vec(rng, 50);
    const KeepOutSphere s{random_vec(rng, 50), 5};
    const KeepOutBox box{Eigen::Vector3d(-10, -5, -8), Eigen::Vector3d(12, 6, 9)};
    // The distance from a point moving along the segment to a convex set is convex in the
    // segment parameter: a coarse scan brackets the minimum and a ternary search narrows it.
    // For a convex function the minimum lies within one scan step of the best scanned point,
    // however coarse the scan; 60 ternary steps narrow that bracket (at most 17 mm) to 1e-9 mm.
    auto minimise = [&](auto dist) {
      constexpr int kScan = 20;
      int best_i = 0;
      double best = dist(a);
      for (int i = 1; i <= kScan; ++i)
        if (const double d = dist(a + (b - a) * (i / double(kScan))); d < best) best = d, best_i = i;
      double lo = std::max(0, best_i - 1) / double(kScan), hi = std::min(kScan, best_i + 1) / double(kScan);
      for (int it = 0; it < 60; ++it) {
        const double m1 = lo + (hi - lo) / 3, m2 = hi - (hi - lo) / 3;
        if (dist(a + (b - a) * m1) < dist(a + (b - a) * m2))
          hi = m2;
        else
          lo = m1;
      }
      return dist(a + (b - a) * ((lo + hi) / 2));
    };
    const double best_s = minimise([&](const Eigen::Vector3d& p) { return (p - s.center).norm(); });
    const double best_b = minimise([&](const Eigen::Vector3d& p) { return point_box_distance(p, box.min, box.max); });
    ASSERT_NEAR(capsule_sphere_clearance(a, b, 3, s), best_s - 3 - 5, 1e-6);
    ASSERT_LE(capsule_sphere_clearance(a, b, 3, s), best_s - 8 + 1e-9);
    ASSERT_NEAR(capsule_box_clearance(a, b, 3, box), best_b - 3, 1e-6);
    ASSERT_LE(capsule_box_clearance(a, b, 3, box), best_b - 3 + 1e-9);
  }
}

TEST(GraspCoupling, ObjectFollowsExactlyAndReleaseStoresThePose) {
  std::mt19937_64 rng(56);
  std::normal_distribution<double> n(0, 1);
  auto random_pose = [&] {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = random_vec(rng, 200);
    T.linear() = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
    return T;
  };
  for (int k = 0; k < 200; ++k) {
    Eigen::Isometry3d A0 = random_pose();
    VirtualObject obj{"cube", ObjectShape::box, Eigen::Vector3d::Constant(20), A0 * Eigen::Translation3d(3, -4, 5) *
                                                                             Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitY())};
    GraspCoupling g;
    VirtualObject far = obj;
    far.T_base_object.translation() += Eigen::Vector3d(500, 0, 0);
    EXPECT_FALSE(g.grasp(far, A0, 10));
    ASSERT_TRUE(g.grasp(obj, A0, 10));
    EXPECT_FALSE(g.grasp(obj, A0, 10));  // one at a time
    const Eigen::Isometry3d X = A0.inverse() * obj.T_base_object;
    Eigen::Isometry3d A = A0;
    for (int i = 0; i < 50; ++i) {
      A = random_pose();
      g.follow(obj, A);
      const Eigen::Isometry3d rel = A.inverse() * obj.T_base_object;
      ASSERT_LT((rel.matrix() - X.matrix()).cwiseAbs().maxCoeff(), 1e-9);
    }
    g.release(obj, A);
    EXPECT_FALSE(g.holding());
    const Eigen::Isometry3d stored = obj.T_base_object;
    g.follow(obj, random_pose());  // not held: does not move
    EXPECT_TRUE(obj.T_base_object.isApprox(stored, 0));
    EXPECT_LT(((A * X).matrix() - stored.matrix()).cwiseAbs().maxCoeff(), 1e-9);
  }
}

}  // namespace
}  // namespace telearm::motion
