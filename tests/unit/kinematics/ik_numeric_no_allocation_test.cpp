// The numeric IK must not allocate in its solve loop: this binary counts every operator new
// around solves on URDF-derived arms (after the solver and workspace are built).
#include "urdf_test_arms.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/ik_solver.hpp"

#include <gtest/gtest.h>

#include "allocation_counter.hpp"

#include <atomic>
#include <cstdlib>
#include <new>


namespace telearm {
namespace {

TEST(NumericIkNoAllocation, SolvesDoNotAllocate) {
  for (const char* file : {"ur5.urdf", "panda.urdf", "so101_class.urdf"}) {
    const RobotModel m = load_urdf_model(testing::data_path(file));
    IkSolverOptions o;
    o.numeric.time_budget_us = 0;
    o.numeric.max_attempts = 50;
    o.numeric.max_solutions = 4;  // forces restarts, so the generator path runs too
    IkSolver solver(m, o);
    IkResult r;
    std::vector<double> q(static_cast<size_t>(m.dof()), 0.3);
    const std::vector<double> seed(static_cast<size_t>(m.dof()), 0.1);
    const Eigen::Isometry3d T = tool_pose(m, q);
    Eigen::Isometry3d far = T;
    far.translation().x() += 5000;  // unreachable: every attempt fails
    const long before = testing::allocation_count();
    double sink = 0;
    for (int k = 0; k < 20; ++k) {
      solver.solve(T, seed, r);
      sink += r.q[0][0];
      solver.solve(far, seed, r);
      sink += r.position_residual_mm;
    }
    EXPECT_EQ(testing::allocation_count() - before, 0) << file;
    EXPECT_TRUE(std::isfinite(sink));
  }
  const long probe = testing::allocation_count();
  auto* v = new std::vector<int>(100);
  delete v;
  EXPECT_GT(testing::allocation_count(), probe);  // the counter sees allocations
}

}  // namespace
}  // namespace telearm
