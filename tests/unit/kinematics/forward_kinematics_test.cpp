// FK checked three independent ways: the thesis's closed-form expansion (thesis experiment 1),
// Orocos KDL on the same DH table, and hand-derived poses from docs/thesis.md §2. Plus fast_sincos.
#include "kdl_chain.hpp"
#include "random_configs.hpp"

#include "telearm/kinematics/fast_trig.hpp"
#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/thesis_closed_form.hpp"
#include "telearm/model/builtin_models.hpp"

#include <gtest/gtest.h>
#include <kdl/chainfksolverpos_recursive.hpp>

#include <array>
#include <cmath>

namespace telearm {
namespace {

constexpr double kDeg = M_PI / 180;

TEST(ForwardKinematics, ThesisClosedFormEqualsMatrixProduct) {
  const RobotModel m = thesis_6dof_model();
  const ThesisLinkLengths L{136.3, 135.7, 128.2};
  std::mt19937_64 rng(1);
  for (int k = 0; k < 20000; ++k) {
    const auto q = testing::random_config(m, rng);
    const Eigen::Isometry3d A = tool_pose(m, q);
    const Eigen::Isometry3d B = thesis_fk_closed_form(L, {q[0], q[1], q[2], q[3], q[4], q[5]});
    ASSERT_LT((A.translation() - B.translation()).norm(), 1e-10) << "k=" << k;
    ASSERT_LT((A.linear() - B.linear()).cwiseAbs().maxCoeff(), 1e-13) << "k=" << k;
  }
}

TEST(ForwardKinematics, MatchesKdlOnTheSameChain) {
  for (const RobotModel& m : {thesis_6dof_model(), thesis_5dof_model()}) {
    const KDL::Chain chain = testing::kdl_chain_of(m);
    KDL::ChainFkSolverPos_recursive kdl(chain);
    std::mt19937_64 rng(2);
    for (int k = 0; k < 5000; ++k) {
      const auto q = testing::random_config(m, rng);
      KDL::JntArray jq(static_cast<unsigned>(m.dof()));
      for (unsigned i = 0; i < jq.rows(); ++i) jq(i) = q[i];
      KDL::Frame F;
      ASSERT_GE(kdl.JntToCart(jq, F), 0);
      const Eigen::Isometry3d T = tool_pose(m, q);
      for (int r = 0; r < 3; ++r) {
        ASSERT_NEAR(T.translation()[r], F.p(r), 1e-10);
        for (int c = 0; c < 3; ++c) ASSERT_NEAR(T.linear()(r, c), F.M(r, c), 1e-13);
      }
    }
  }
}

// Random chains in both conventions (with offsets and locked rows), against KDL.
RobotModel random_chain(DhConvention conv, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> len(-300, 300), ang(-M_PI, M_PI);
  const double alphas[] = {0, M_PI / 2, -M_PI / 2};
  std::vector<RobotModel::DhJointSpec> rows;
  for (int i = 0; i < 7; ++i) {
    RobotModel::DhJointSpec r{std::string(1, static_cast<char>('a' + i)), i == 4 ? JointType::fixed : JointType::revolute,
                              {len(rng), i % 2 ? alphas[rng() % 3] : ang(rng), len(rng), ang(rng)}, -M_PI, M_PI, 0, 0, ang(rng)};
    rows.push_back(r);
  }
  return RobotModel::from_dh("random", conv, rows);
}

TEST(ForwardKinematics, BothDhConventionsMatchKdl) {
  std::mt19937_64 rng(31);
  for (DhConvention conv : {DhConvention::standard, DhConvention::modified}) {
    for (int c = 0; c < 50; ++c) {
      const RobotModel m = random_chain(conv, rng);
      const KDL::Chain chain = testing::kdl_chain_of(m);  // the solver keeps a reference
      KDL::ChainFkSolverPos_recursive kdl(chain);
      FkWorkspace ws(m);
      for (int k = 0; k < 100; ++k) {
        const auto q = testing::random_config(m, rng);
        KDL::JntArray jq(static_cast<unsigned>(m.dof()));
        for (unsigned i = 0; i < jq.rows(); ++i) jq(i) = q[i];
        KDL::Frame F;
        ASSERT_GE(kdl.JntToCart(jq, F), 0);
        forward_kinematics(m, q, ws);
        for (const Eigen::Isometry3d& T : {tool_pose(m, q), ws.T_base_tool})
          for (int r = 0; r < 3; ++r) {
            ASSERT_NEAR(T.translation()[r], F.p(r), 1e-9);
            for (int cc = 0; cc < 3; ++cc) ASSERT_NEAR(T.linear()(r, cc), F.M(r, cc), 1e-12);
          }
      }
    }
  }
}

// The two packed six-row paths (DhChain6): right-angle chains with any a, d and offsets, and
// the spherical-wrist family's closed form, with and without a tool transform, against KDL
// and the all-frames loop (which never takes them).
RobotModel random_six_row_chain(bool spherical_wrist, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> len(-300, 300), ang(-M_PI, M_PI);
  const double alphas[] = {0, M_PI / 2, -M_PI / 2};
  const double wrist_alphas[] = {M_PI / 2, 0, -M_PI / 2, M_PI / 2, M_PI / 2, 0};
  std::vector<RobotModel::DhJointSpec> rows;
  for (int i = 0; i < 6; ++i) {
    DhRow dh{len(rng), alphas[rng() % 3], len(rng), ang(rng)};
    if (spherical_wrist) {
      dh.alpha_rad = wrist_alphas[i];
      dh.a_mm = (i == 1 || i == 2) ? std::abs(dh.a_mm) + 1 : 0.0;
      dh.d_mm = (i == 0 || i == 5) ? dh.d_mm : 0.0;
    }
    rows.push_back({std::string(1, static_cast<char>('a' + i)), JointType::revolute, dh, -M_PI, M_PI, 0, 0, 0});
  }
  return RobotModel::from_dh("six", DhConvention::standard, rows);
}

TEST(ForwardKinematics, PackedSixRowPathsMatchKdlAndTheFrameLoop) {
  std::mt19937_64 rng(32);
  for (const bool wrist : {false, true}) {
    for (int c = 0; c < 40; ++c) {
      const RobotModel base = random_six_row_chain(wrist, rng);
      ASSERT_EQ(base.dh_chain6().shape, wrist ? DhChain6::Shape::spherical_wrist : DhChain6::Shape::right_angle);
      const KDL::Chain chain = testing::kdl_chain_of(base);
      KDL::ChainFkSolverPos_recursive kdl(chain);
      // The same chain with a tool transform: the packed path, then T_flange_tool.
      const Eigen::Isometry3d T_tool = Eigen::Translation3d(10, -20, 30) * Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized());
      std::vector<RobotModel::DhJointSpec> rows;
      for (const Joint& j : base.joints()) rows.push_back({j.name, j.type, *j.dh, j.min, j.max, 0, 0, 0});
      const RobotModel tooled = RobotModel::from_dh("six-tool", DhConvention::standard, rows, T_tool);
      FkWorkspace ws(base);
      for (int k = 0; k < 200; ++k) {
        auto q = testing::random_config(base, rng);
        if (k == 0) std::fill(q.begin(), q.end(), 0.0);
        KDL::JntArray jq(6);
        for (unsigned i = 0; i < 6; ++i) jq(i) = q[i];
        KDL::Frame F;
        ASSERT_GE(kdl.JntToCart(jq, F), 0);
        const Eigen::Isometry3d T = tool_pose(base, q);
        forward_kinematics(base, q, ws);
        for (int r = 0; r < 3; ++r) {
          ASSERT_NEAR(T.translation()[r], F.p(r), 1e-9) << "wrist=" << wrist << " c=" << c << " k=" << k;
          for (int cc = 0; cc < 3; ++cc) ASSERT_NEAR(T.linear()(r, cc), F.M(r, cc), 1e-13);
        }
        ASSERT_LT((T.matrix() - ws.T_base_tool.matrix()).cwiseAbs().maxCoeff(), 1e-10);
        ASSERT_EQ(T.matrix().row(3), Eigen::RowVector4d(0, 0, 0, 1));
        ASSERT_LT((tool_pose(tooled, q).matrix() - (T * T_tool).matrix()).cwiseAbs().maxCoeff(), 1e-10);
      }
      // Non-finite and huge angles take the per-lane libm fallback, never garbage.
      auto q = testing::random_config(base, rng);
      q[3] = 1e7;
      KDL::JntArray jq(6);
      for (unsigned i = 0; i < 6; ++i) jq(i) = q[i];
      KDL::Frame F;
      ASSERT_GE(kdl.JntToCart(jq, F), 0);
      const Eigen::Isometry3d T = tool_pose(base, q);
      // (q + offset rounds at 1e7 rad by ~1e-9 rad; KDL rotates by q and the offset apart.)
      for (int r = 0; r < 3; ++r) ASSERT_NEAR(T.translation()[r], F.p(r), 1e-6);
      q[3] = std::nan("");
      EXPECT_TRUE(tool_pose(base, q).matrix().array().isNaN().any());
    }
  }
  // Not packed: a prismatic row, a locked row, seven rows.
  EXPECT_EQ(thesis_5dof_model().dh_chain6().shape, DhChain6::Shape::none);
  EXPECT_EQ(thesis_6dof_model().dh_chain6().shape, DhChain6::Shape::spherical_wrist);
}

TEST(ForwardKinematics, PrismaticRowsMoveAlongZ) {
  // Standard DH prismatic row: Rz(theta) Tz(d + q) Tx(a) Rx(alpha), built by hand here.
  const RobotModel m = RobotModel::from_dh(
      "slide", DhConvention::standard,
      {{"turn", JointType::revolute, {10, M_PI / 2, 5, 0.2}, -M_PI, M_PI, 0, 0, 0},
       {"slide", JointType::prismatic, {20, -M_PI / 2, 30, 0.4}, 0, 100, 0, 0, 0}});
  const std::array<double, 2> q{0.7, 42.0};
  const Eigen::Isometry3d expected = rot_z(0.7 + 0.2) * trans_z(5) * trans_x(10) * rot_x(M_PI / 2) *
                                     rot_z(0.4) * trans_z(30 + 42.0) * trans_x(20) * rot_x(-M_PI / 2);
  EXPECT_TRUE(tool_pose(m, q).isApprox(expected, 1e-12));
  const RobotModel mm = RobotModel::from_dh(
      "slide-modified", DhConvention::modified,
      {{"turn", JointType::revolute, {10, M_PI / 2, 5, 0.2}, -M_PI, M_PI, 0, 0, 0},
       {"slide", JointType::prismatic, {20, -M_PI / 2, 30, 0.4}, 0, 100, 0, 0, 0}});
  const Eigen::Isometry3d expected_modified = rot_x(M_PI / 2) * trans_x(10) * rot_z(0.7 + 0.2) * trans_z(5) *
                                              rot_x(-M_PI / 2) * trans_x(20) * rot_z(0.4) * trans_z(30 + 42.0);
  EXPECT_TRUE(tool_pose(mm, q).isApprox(expected_modified, 1e-12));
}

TEST(ForwardKinematics, SpecPoses) {
  const RobotModel m = thesis_6dof_model();
  // q = 0: arm along +x0, wrist centre at x = a2 + a3 = 272, approach pointing down.
  const Eigen::Isometry3d T0 = tool_pose(m, std::array<double, 6>{});
  EXPECT_NEAR((T0.translation() - Eigen::Vector3d(272, 0, -128.2)).norm(), 0, 1e-12);
  EXPECT_NEAR((T0.linear().col(2) - Eigen::Vector3d(0, 0, -1)).norm(), 0, 1e-15);
  // The vertical configuration (home): straight up, tool point at a2 + a3 + d6.
  const Eigen::VectorXd home = m.home();
  const Eigen::Isometry3d Tv = tool_pose(m, as_span(home));
  EXPECT_NEAR((Tv.translation() - Eigen::Vector3d(0, 0, 400.2)).norm(), 0, 1e-12);
  EXPECT_NEAR((Tv.linear().col(2) - Eigen::Vector3d(0, 0, 1)).norm(), 0, 1e-15);
  // docs/thesis.md §5: the thesis's printed example q = (41, 108, -140, 36, 159, -57) deg gives
  // about (109.0, 130.5, 139.5) mm from the DH table.
  const std::array<double, 6> qx{41 * kDeg, 108 * kDeg, -140 * kDeg, 36 * kDeg, 159 * kDeg, -57 * kDeg};
  const Eigen::Vector3d p = tool_pose(m, qx).translation();
  EXPECT_NEAR(p.x(), 109.0, 0.1);
  EXPECT_NEAR(p.y(), 130.5, 0.1);
  EXPECT_NEAR(p.z(), 139.5, 0.1);
}

TEST(ForwardKinematics, AllFramesAgreeWithToolPoseAndChainFrames) {
  const RobotModel m = thesis_5dof_model();
  FkWorkspace ws(m);
  std::mt19937_64 rng(3);
  for (int k = 0; k < 1000; ++k) {
    const auto q = testing::random_config(m, rng);
    forward_kinematics(m, q, ws);
    ASSERT_TRUE(ws.T_base_tool.isApprox(tool_pose(m, q), 1e-14));
    ASSERT_EQ(ws.T_base_link.size(), 7u);
    // Spherical wrist: frames 3, 4 and 5 share one origin (the wrist centre).
    ASSERT_LT((ws.T_base_link[3].translation() - ws.T_base_link[5].translation()).norm(), 1e-10);
    // Frame 5 is 4 rotated by the locked q4 = 0 about z3, frame 1 sits at the base origin.
    ASSERT_LT(ws.T_base_link[1].translation().norm(), 1e-12);
  }
}

TEST(FastAtan2, MatchesLibmWithinAFewUlp) {
  std::mt19937_64 rng(17);
  std::normal_distribution<double> n(0, 1);
  std::uniform_real_distribution<double> e(-30, 30);
  double worst = 0;
  for (int k = 0; k < 500000; ++k) {
    const double y = n(rng) * std::pow(10.0, e(rng) / 10), x = n(rng) * std::pow(10.0, e(rng) / 10);
    const double ref = std::atan2(y, x);
    worst = std::max(worst, std::abs(fast_atan2(y, x) - ref) / std::max(1.0, std::abs(ref)));
  }
  EXPECT_LT(worst, 5e-16);
  // Axes and signed zeros as the IK meets them.
  EXPECT_EQ(fast_atan2(0.0, 1.0), 0.0);
  EXPECT_NEAR(fast_atan2(0.0, -1.0), M_PI, 1e-16);
  EXPECT_NEAR(fast_atan2(1.0, 0.0), M_PI / 2, 1e-16);
  EXPECT_NEAR(fast_atan2(-1.0, 0.0), -M_PI / 2, 1e-16);
  EXPECT_NEAR(fast_atan2(-1e-300, -1.0), -M_PI, 1e-16);
  EXPECT_EQ(fast_atan2(0.0, 0.0), 0.0);
  EXPECT_NEAR(fast_atan2(1.0, 1.0), M_PI / 4, 1e-16);
  EXPECT_NEAR(fast_atan2(0.5, 1.0), std::atan(0.5), 1e-16);
  EXPECT_TRUE(std::isnan(fast_atan2(std::nan(""), 1.0)));
  EXPECT_EQ(fast_round(2.5), 2.0);
  EXPECT_EQ(fast_round(-3.7), -4.0);
}

TEST(FastSinCos, MatchesLibmWithinAFewUlp) {
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(-50, 50), big(-1e5, 1e5);
  double worst = 0;
  for (int k = 0; k < 200000; ++k) {
    const double x = k % 4 == 0 ? big(rng) : u(rng);
    double s, c;
    fast_sincos(x, s, c);
    worst = std::max({worst, std::abs(s - std::sin(x)), std::abs(c - std::cos(x))});
  }
  EXPECT_LT(worst, 4e-16);
  double s, c;
  fast_sincos(1e9, s, c);  // outside the fast range: falls back to libm
  EXPECT_EQ(s, std::sin(1e9));
  fast_sincos(std::nan(""), s, c);
  EXPECT_TRUE(std::isnan(s) && std::isnan(c));
  fast_sincos(M_PI / 2, s, c);
  EXPECT_NEAR(s, 1.0, 1e-16);
}

}  // namespace
}  // namespace telearm
