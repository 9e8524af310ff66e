// Closed-form IK: FK -> IK -> FK round trips over 100k seeded configurations, the generating
// configuration among the branches, singular cases, limits, unwrapping along a path, the
// restricted workspace (statuses, residuals, minimality) and the five-joint arm.
#include "random_configs.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/ik_analytic.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/builtin_models.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cmath>

namespace telearm {
namespace {

constexpr double kDeg = M_PI / 180;

std::span<const double> branch(const IkResult& r, int slot) {
  return {r.q[static_cast<size_t>(slot)].data(), static_cast<size_t>(r.dof)};
}

double pos_err(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) { return (a.translation() - b.translation()).norm(); }
double rot_err(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) { return rotation_distance_rad(a.linear(), b.linear()); }

void expect_all_valid_branches_reach(const RobotModel& m, const IkResult& r, const Eigen::Isometry3d& T, double tol_mm = 1e-9) {
  for (int s = 0; s < r.branch_count; ++s) {
    if (r.status[static_cast<size_t>(s)] != BranchStatus::valid) continue;
    for (int i = 0; i < r.dof; ++i) ASSERT_TRUE(std::isfinite(r.q[static_cast<size_t>(s)][static_cast<size_t>(i)]));
    const Eigen::Isometry3d F = tool_pose(m, branch(r, s));
    ASSERT_LE(pos_err(F, T), tol_mm) << "branch " << s;
    ASSERT_LE(rot_err(F, T), 1e-9) << "branch " << s;
  }
}

TEST(AnalyticIk, DetectsTheFamily) {
  EXPECT_TRUE(spherical_wrist_arm_of(thesis_6dof_model()).has_value());
  const auto a5 = spherical_wrist_arm_of(thesis_5dof_model());
  ASSERT_TRUE(a5.has_value());
  EXPECT_TRUE(a5->five_dof);
  RobotModel::DhJointSpec row{"j", JointType::revolute, {10, 0, 0, 0}, -1, 1, 0, 0, 0};
  EXPECT_FALSE(spherical_wrist_arm_of(RobotModel::from_dh("planar", DhConvention::standard, {row})).has_value());
  EXPECT_THROW(AnalyticIk(RobotModel::from_dh("planar", DhConvention::standard, {row})), std::invalid_argument);
}

TEST(AnalyticIk, RoundTrip100kConfigurationsSixJoints) {
  const RobotModel m = thesis_6dof_model();
  const AnalyticIk ik(m);
  std::mt19937_64 rng(20141114);
  IkResult r;
  int generator_checked = 0;
  for (int k = 0; k < 100000; ++k) {
    const auto q = testing::random_config(m, rng);
    const Eigen::Isometry3d T = tool_pose(m, q);
    // Seed far from q: the solver must find every branch on its own.
    const std::array<double, 6> zero{};
    ik.solve(T, zero, r);
    ASSERT_EQ(r.reachability, Reachability::exact) << "k=" << k;
    ASSERT_EQ(r.valid_count(), 8) << "k=" << k;  // limits are +-180 deg: all branches exist
    expect_all_valid_branches_reach(m, r, T);
    // Seeded with the generating configuration, the nearest branch is that configuration
    // (away from the singular sets, where joints are not unique).
    const double wxy = std::hypot(T.translation().x() - 128.2 * T.linear()(0, 2), T.translation().y() - 128.2 * T.linear()(1, 2));
    if (std::abs(std::sin(q[4])) > 1e-6 && std::abs(std::sin(q[2])) > 1e-6 && wxy > 1e-6) {
      ik.solve(T, q, r);
      ASSERT_GE(r.nearest, 0);
      for (int i = 0; i < 6; ++i)
        ASSERT_NEAR(r.q[static_cast<size_t>(r.nearest)][static_cast<size_t>(i)], q[static_cast<size_t>(i)], 1e-8)
            << "k=" << k << " joint " << i;
      ++generator_checked;
    }
  }
  EXPECT_GT(generator_checked, 99000);
}

TEST(AnalyticIk, BranchSlotsAreStable) {
  // Slot = 4 * shoulder + 2 * elbow + wrist: the shoulder pair differs in q1 by pi, the elbow
  // pair in the sign of q3, the wrist pair in the sign of q5.
  const RobotModel m = thesis_6dof_model();
  const AnalyticIk ik(m);
  const std::array<double, 6> q{0.4, 0.5, -0.9, 0.3, 0.8, -0.2};
  IkResult r;
  ik.solve(tool_pose(m, q), q, r);
  for (int s = 0; s < 8; ++s) {
    const auto& b = r.q[static_cast<size_t>(s)];
    EXPECT_NEAR(std::abs(wrap_to_pi(b[0] - r.q[0][0])), (s & 4) ? M_PI : 0, 1e-9) << s;
    EXPECT_EQ(b[2] > 0, (s & 2) == 0) << s;
    EXPECT_EQ(std::sin(b[4]) > 0, (s & 1) == 0) << s;
  }
}

TEST(AnalyticIk, SingularCasesAreFiniteValidAndKeepTheSeed) {
  const RobotModel m = thesis_6dof_model();
  const AnalyticIk ik(m);
  IkResult r;
  // q = 0: elbow straight (wrist centre at full reach) and wrist singular (q5 = 0) at once.
  const std::array<double, 6> zero{};
  ik.solve(tool_pose(m, zero), zero, r);
  EXPECT_EQ(r.reachability, Reachability::exact);
  EXPECT_GT(r.valid_count(), 0);
  expect_all_valid_branches_reach(m, r, tool_pose(m, zero));
  // Wrist centre on the base axis (home, arm straight up): q1 is free and keeps the seed.
  const std::array<double, 6> up{0, M_PI / 2, 0, 0, M_PI / 2, 0};
  const std::array<double, 6> seed{0.7, 1.5, 0.1, 0.2, 1.5, 0.3};
  const Eigen::Isometry3d Tup = tool_pose(m, up);
  ik.solve(Tup, seed, r);
  ASSERT_GE(r.nearest, 0);
  expect_all_valid_branches_reach(m, r, Tup);
  EXPECT_NEAR(r.q[static_cast<size_t>(r.nearest)][0], 0.7, 1e-12);
  // q5 = 0 with the wrist centre elsewhere: q4 keeps the seed, q6 absorbs the rest.
  const std::array<double, 6> wq{0.3, 0.9, -1.1, 0.5, 0.0, -0.4};
  const std::array<double, 6> wseed{0.3, 0.9, -1.1, -1.0, 0.0, 0.0};
  const Eigen::Isometry3d Tw = tool_pose(m, wq);
  ik.solve(Tw, wseed, r);
  ASSERT_GE(r.nearest, 0);
  expect_all_valid_branches_reach(m, r, Tw);
  EXPECT_NEAR(r.q[static_cast<size_t>(r.nearest)][3], -1.0, 1e-12);
  // Near-singular wrist (q5 tiny but not zero): still exact to 1e-9.
  for (double q5 : {1e-13, 1e-11, 1e-9, 1e-7}) {
    std::array<double, 6> q = wq;
    q[4] = q5;
    ik.solve(tool_pose(m, q), q, r);
    expect_all_valid_branches_reach(m, r, tool_pose(m, q));
  }
}

TEST(AnalyticIk, JointLimitsFlagBranchesAndChooseWithinThem) {
  // The thesis arm with servo-like ranges: the IK must report branches outside them.
  std::vector<RobotModel::DhJointSpec> rows;
  const RobotModel base = thesis_6dof_model();
  for (const Joint& j : base.joints())
    rows.push_back({j.name, j.type, *j.dh, -90 * kDeg, 90 * kDeg, 0, 0, 0});
  const RobotModel m = RobotModel::from_dh("limited", DhConvention::standard, rows);
  const AnalyticIk ik(m);
  std::mt19937_64 rng(12);
  IkResult r;
  int partially = 0;
  for (int k = 0; k < 20000; ++k) {
    const auto q = testing::random_config(m, rng);
    const Eigen::Isometry3d T = tool_pose(m, q);
    ik.solve(T, std::array<double, 6>{}, r);
    ASSERT_NE(r.reachability, Reachability::unreachable);
    ASSERT_GE(r.valid_count(), 1);
    for (int s = 0; s < 8; ++s)
      if (r.status[static_cast<size_t>(s)] == BranchStatus::valid) {
        ASSERT_TRUE(m.within_limits(Eigen::Map<const Eigen::VectorXd>(r.q[static_cast<size_t>(s)].data(), 6)));
      }
    expect_all_valid_branches_reach(m, r, T);
    partially += r.valid_count() < 8;
  }
  EXPECT_GT(partially, 1000);
  // Every joint confined to [0.1, 0.2] rad: a pose far from there has no valid branch.
  std::vector<RobotModel::DhJointSpec> locked_rows = rows;
  for (auto& row : locked_rows) {
    row.min = 0.1;
    row.max = 0.2;
    row.home = 0.15;
  }
  const RobotModel narrow = RobotModel::from_dh("narrow", DhConvention::standard, locked_rows);
  const AnalyticIk ik_narrow(narrow);
  ik_narrow.solve(tool_pose(base, std::array<double, 6>{1.5, 1.0, -1.0, 1.0, 1.0, 1.0}), std::array<double, 6>{}, r);
  EXPECT_EQ(r.reachability, Reachability::unreachable);
  EXPECT_EQ(r.nearest, -1);
}

TEST(AnalyticIk, ContinuousPathNeverJumpsByTwoPi) {
  // Wide limits (four turns each way) so wrapping is the solver's choice, not the limits'.
  std::vector<RobotModel::DhJointSpec> rows;
  const RobotModel thesis = thesis_6dof_model();
  for (const Joint& j : thesis.joints()) rows.push_back({j.name, j.type, *j.dh, -8 * M_PI, 8 * M_PI, 0, 0, 0});
  const RobotModel m = RobotModel::from_dh("wide", DhConvention::standard, rows);
  const AnalyticIk ik(m);
  // The tool circles the base three times while rolling: q1 and q6 must grow past pi smoothly.
  std::array<double, 6> prev{0.0, 0.4, -0.8, 0.2, 0.9, 0.0};
  IkResult r;
  const int steps = 3000;
  for (int k = 1; k <= steps; ++k) {
    const double t = 3 * 2 * M_PI * k / steps;
    const std::array<double, 6> q{t, 0.4 + 0.2 * std::sin(t), -0.8, 0.2, 0.9, 0.5 * t};
    const Eigen::Isometry3d T = tool_pose(m, q);
    ik.solve(T, prev, r);
    ASSERT_GE(r.nearest, 0);
    const auto& b = r.q[static_cast<size_t>(r.nearest)];
    for (int i = 0; i < 6; ++i) ASSERT_LT(std::abs(b[static_cast<size_t>(i)] - prev[static_cast<size_t>(i)]), 0.05) << "step " << k << " joint " << i;
    for (int i = 0; i < 6; ++i) prev[static_cast<size_t>(i)] = b[static_cast<size_t>(i)];
  }
  EXPECT_NEAR(prev[0], 6 * M_PI, 1e-6);  // three whole turns, unwrapped
  EXPECT_NEAR(prev[5], 3 * M_PI, 1e-6);
}

TEST(RestrictedWorkspace, OutOfReachPointIsClampedToTheNearestReachable) {
  const RobotModel m = thesis_6dof_model();
  const AnalyticIk ik(m);
  std::mt19937_64 rng(13);
  std::normal_distribution<double> n(0, 1);
  IkResult r;
  const double reach = 136.3 + 135.7 + 128.2;
  for (int k = 0; k < 2000; ++k) {
    const Eigen::Vector3d dir = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = dir * (reach + 1 + 500 * std::uniform_real_distribution<double>(0, 1)(rng));
    T.linear() = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
    ik.solve(T, std::array<double, 6>{}, r);
    ASSERT_EQ(r.reachability, Reachability::position_clamped);
    ASSERT_NEAR(r.position_residual_mm, T.translation().norm() - reach, 1e-9);
    ASSERT_NEAR(r.T_base_tool_solved.translation().norm(), reach, 1e-9);
    expect_all_valid_branches_reach(m, r, r.T_base_tool_solved, 1e-6);
  }
}

TEST(RestrictedWorkspace, UnreachableApproachKeepsThePointAndTurnsMinimally) {
  const RobotModel m = thesis_6dof_model();
  const AnalyticIk ik(m);
  std::mt19937_64 rng(14);
  std::normal_distribution<double> n(0, 1);
  IkResult r, other;
  int adjusted = 0;
  for (int k = 0; k < 5000; ++k) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized() * std::uniform_real_distribution<double>(200, 395)(rng);
    T.linear() = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
    ik.solve(T, std::array<double, 6>{}, r);
    ASSERT_NE(r.reachability, Reachability::unreachable);
    ASSERT_NE(r.reachability, Reachability::position_clamped);
    if (r.reachability == Reachability::exact) {
      ASSERT_EQ(r.orientation_residual_rad, 0);
      expect_all_valid_branches_reach(m, r, T);
      continue;
    }
    ++adjusted;
    ASSERT_EQ(r.position_residual_mm, 0.0);
    ASSERT_GT(r.orientation_residual_rad, 0);
    expect_all_valid_branches_reach(m, r, r.T_base_tool_solved, 1e-8);
    // Minimality: no random reachable orientation at the same point is closer to the target.
    for (int t = 0; t < 20; ++t) {
      Eigen::Isometry3d C = T;
      C.linear() = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
      ik.solve(C, std::array<double, 6>{}, other);
      if (other.reachability != Reachability::exact) continue;
      ASSERT_GE(rot_err(C, T) + 1e-9, r.orientation_residual_rad);
    }
  }
  EXPECT_GT(adjusted, 500);
}

TEST(FiveJointArm, InPlaneApproachIsExact) {
  const RobotModel m = thesis_5dof_model();
  const AnalyticIk ik(m);
  std::mt19937_64 rng(15);
  IkResult r;
  for (int k = 0; k < 50000; ++k) {
    const auto q = testing::random_config(m, rng);
    const Eigen::Isometry3d T = tool_pose(m, q);
    ik.solve(T, std::array<double, 5>{}, r);
    ASSERT_EQ(r.reachability, Reachability::exact) << "k=" << k << " residual " << r.orientation_residual_rad;
    ASSERT_EQ(r.dof, 5);
    ASSERT_EQ(r.valid_count(), 4);
    expect_all_valid_branches_reach(m, r, T, 1e-8);
    if (std::abs(std::sin(q[2])) > 1e-6 && std::abs(std::sin(q[3])) > 1e-6) {
      ik.solve(T, q, r);
      for (int i = 0; i < 5; ++i)
        ASSERT_NEAR(r.q[static_cast<size_t>(r.nearest)][static_cast<size_t>(i)], q[static_cast<size_t>(i)], 1e-7) << "k=" << k;
    }
  }
}

TEST(FiveJointArm, OutOfPlaneApproachIsProjectedAndReported) {
  const RobotModel m = thesis_5dof_model();
  const AnalyticIk ik(m);
  std::mt19937_64 rng(16);
  std::normal_distribution<double> n(0, 1);
  IkResult r, other;
  for (int k = 0; k < 3000; ++k) {
    const auto q = testing::random_config(m, rng);
    Eigen::Isometry3d T = tool_pose(m, q);
    // Tilt the approach out of the arm's vertical plane.
    T.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized()).toRotationMatrix() * T.linear();
    ik.solve(T, std::array<double, 5>{}, r);
    ASSERT_NE(r.reachability, Reachability::exact);
    ASSERT_NE(r.reachability, Reachability::unreachable);
    const Eigen::Isometry3d& S = r.T_base_tool_solved;
    const Eigen::Vector3d p = S.translation(), a = S.linear().col(2);
    // The solved approach lies in the vertical plane through the base axis and the tool point.
    const Eigen::Vector3d plane_normal = Eigen::Vector3d(-p.y(), p.x(), 0).normalized();
    ASSERT_LT(std::abs(a.dot(plane_normal)), 1e-9);
    expect_all_valid_branches_reach(m, r, S, 1e-8);
    if (r.reachability == Reachability::orientation_adjusted) {
      ASSERT_EQ(r.position_residual_mm, 0.0);
      // No exact in-plane orientation at this point beats the projection.
      for (int t = 0; t < 10; ++t) {
        const auto qc = testing::random_config(m, rng);
        Eigen::Isometry3d C = tool_pose(m, qc);
        if ((C.translation() - T.translation()).norm() > 1e-6) continue;  // only same-point candidates count
        ASSERT_GE(rot_err(C, T) + 1e-9, r.orientation_residual_rad);
      }
    }
  }
}

}  // namespace
}  // namespace telearm
