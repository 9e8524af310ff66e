// Geometric Jacobian against central finite differences of FK, and the singularity measures.
#include "random_configs.hpp"

#include "telearm/kinematics/jacobian.hpp"
#include "telearm/model/builtin_models.hpp"

#include <gtest/gtest.h>

namespace telearm {
namespace {

TEST(Jacobian, MatchesFiniteDifferencesOfFk) {
  for (const RobotModel& m : {thesis_6dof_model(), thesis_5dof_model()}) {
    FkWorkspace ws(m);
    Jacobian J(6, m.dof());
    std::mt19937_64 rng(9);
    for (int k = 0; k < 2000; ++k) {
      auto q = testing::random_config(m, rng);
      forward_kinematics(m, q, ws);
      geometric_jacobian(m, ws, J);
      const Eigen::Isometry3d T = ws.T_base_tool;
      const double h = 1e-6;
      for (int i = 0; i < m.dof(); ++i) {
        auto qp = q, qm = q;
        qp[static_cast<size_t>(i)] += h;
        qm[static_cast<size_t>(i)] -= h;
        const Eigen::Isometry3d Tp = tool_pose(m, qp), Tm = tool_pose(m, qm);
        const Eigen::Vector3d v = (Tp.translation() - Tm.translation()) / (2 * h);
        // Angular velocity: vee of dR/dq R^T.
        const Eigen::Matrix3d W = (Tp.linear() - Tm.linear()) / (2 * h) * T.linear().transpose();
        const Eigen::Vector3d w(W(2, 1), W(0, 2), W(1, 0));
        ASSERT_LT((J.block<3, 1>(0, i) - v).norm(), 1e-5) << m.name() << " k=" << k << " joint " << i;
        ASSERT_LT((J.block<3, 1>(3, i) - w).norm(), 1e-8) << m.name() << " k=" << k << " joint " << i;
      }
    }
  }
}

TEST(Jacobian, ManipulabilityAndConditionNumberSeeSingularities) {
  const RobotModel m = thesis_6dof_model();
  FkWorkspace ws(m);
  Jacobian J(6, 6);
  const std::array<double, 6> good{0.3, 0.8, -1.2, 0.4, 0.9, 0.1};
  forward_kinematics(m, good, ws);
  geometric_jacobian(m, ws, J);
  const double w_good = manipulability(J), k_good = condition_number(J);
  EXPECT_GT(w_good, 1.0);
  EXPECT_GE(k_good, 1.0);
  EXPECT_NEAR(w_good, std::abs(J.determinant()), 1e-6 * w_good);
  // Wrist singular (q5 = 0): z4 and z6 align.
  const std::array<double, 6> wrist{0.3, 0.8, -1.2, 0.4, 0.0, 0.1};
  forward_kinematics(m, wrist, ws);
  geometric_jacobian(m, ws, J);
  EXPECT_LT(manipulability(J), 1e-6);
  EXPECT_GT(condition_number(J), 1e12);
  // Approaching it, the condition number grows monotonically.
  double last = 0;
  for (double q5 : {0.5, 0.2, 0.1, 0.05, 0.01}) {
    std::array<double, 6> q = good;
    q[4] = q5;
    forward_kinematics(m, q, ws);
    geometric_jacobian(m, ws, J);
    const double k = condition_number(J);
    EXPECT_GT(k, last);
    last = k;
  }
}

}  // namespace
}  // namespace telearm
