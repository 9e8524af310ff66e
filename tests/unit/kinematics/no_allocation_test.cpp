// The control loop's kinematics must not allocate: this binary counts every operator new and
// runs FK, all-frame FK, the Jacobian and the closed-form IK after setup.
#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/ik_analytic.hpp"
#include "telearm/kinematics/jacobian.hpp"
#include "telearm/model/builtin_models.hpp"

#include <gtest/gtest.h>

#include "allocation_counter.hpp"

#include <atomic>
#include <cstdlib>
#include <new>


namespace telearm {
namespace {

TEST(NoAllocation, HotPathsDoNotAllocate) {
  for (const RobotModel& m : {thesis_6dof_model(), thesis_5dof_model()}) {
    FkWorkspace ws(m);
    Jacobian J(6, m.dof());
    const AnalyticIk ik(m);
    IkResult r;
    std::array<double, 6> q{0.1, 0.5, -0.7, 0.2, 0.9, 0.3};
    const std::span<const double> qs(q.data(), static_cast<size_t>(m.dof()));
    const long before = testing::allocation_count();
    double sink = 0;
    for (int k = 0; k < 1000; ++k) {
      q[0] = 0.001 * k;
      const Eigen::Isometry3d T = tool_pose(m, qs);
      forward_kinematics(m, qs, ws);
      geometric_jacobian(m, ws, J);
      ik.solve(T, qs, r);
      sink += T.translation().x() + J(0, 0) + r.q[0][0];
    }
    EXPECT_EQ(testing::allocation_count() - before, 0) << m.name();
    EXPECT_TRUE(std::isfinite(sink));
    // The counter does see allocations (the test can fail).
    const long probe = testing::allocation_count();
    auto* v = new std::vector<int>(100);
    delete v;
    EXPECT_GT(testing::allocation_count(), probe);
  }
}

}  // namespace
}  // namespace telearm
