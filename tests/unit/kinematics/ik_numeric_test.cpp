// Numeric IK and the IK facade: 10k seeded random reachable poses per test arm (FK of random
// configurations), every reported solution verified by FK and the limits; determinism;
// nearest-to-seed; the modes; agreement with the closed form; the facade's choice; options.
#include "random_configs.hpp"
#include "urdf_test_arms.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/ik_solver.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/builtin_models.hpp"

#include <gtest/gtest.h>

#include <cstring>
#include <random>

namespace telearm {
namespace {

using testing::data_path;

// Deterministic settings: no wall-clock budget, the attempt cap ends the search.
NumericIkOptions deterministic(IkMode mode) {
  NumericIkOptions o;
  o.mode = mode;
  o.time_budget_us = 0;
  o.max_attempts = 300;
  return o;
}

std::span<const double> slot(const IkResult& r, int s) {
  return {r.q[static_cast<size_t>(s)].data(), static_cast<size_t>(r.dof)};
}

// What the mode promises, checked through FK: position, and the orientation part it constrains.
void expect_reaches(const RobotModel& m, const Eigen::Isometry3d& target, std::span<const double> q, const NumericIkOptions& o,
                    const std::string& what) {
  const Eigen::Isometry3d T = tool_pose(m, q);
  ASSERT_LE((T.translation() - target.translation()).norm(), o.position_tolerance_mm * (1 + 1e-9)) << what;
  if (o.mode == IkMode::full_pose) {
    ASSERT_LE(rotation_distance_rad(T.linear(), target.linear()), o.orientation_tolerance_rad * 1.01) << what;
  }
  if (o.mode == IkMode::position_approach) {
    const Eigen::Vector3d a = T.linear() * o.approach_axis_tool, at = target.linear() * o.approach_axis_tool;
    ASSERT_LE(std::atan2(a.cross(at).norm(), a.dot(at)), o.orientation_tolerance_rad * 1.01) << what;
  }
  Eigen::VectorXd qv(static_cast<Eigen::Index>(q.size()));
  for (size_t i = 0; i < q.size(); ++i) qv[static_cast<Eigen::Index>(i)] = q[i];
  ASSERT_TRUE(m.within_limits(qv)) << what;
}

class NumericIkArms : public ::testing::TestWithParam<testing::TestArm> {};

TEST_P(NumericIkArms, RandomReachablePosesAreSolvedAndVerified) {
  const testing::TestArm& arm = GetParam();
  const RobotModel m = load_urdf_model(data_path(arm.urdf_file));
  const NumericIkOptions o = deterministic(arm.mode);
  const NumericIk ik(m, o);
  NumericIkWorkspace ws(m);
  IkResult r;
  NumericIkStats st;
  std::mt19937_64 rng(1000 + static_cast<unsigned>(m.dof()));
  const int n = testing::ik_pose_count();
  const Eigen::VectorXd home = m.home();
  int solved = 0, attempts = 0;
  for (int k = 0; k < n; ++k) {
    const std::vector<double> q0 = testing::random_config(m, rng);
    const Eigen::Isometry3d target = tool_pose(m, q0);
    ik.solve(target, as_span(home), ws, r, &st);
    attempts += st.attempts;
    EXPECT_FALSE(st.budget_exhausted);
    if (r.reachability != Reachability::exact) continue;
    ++solved;
    ASSERT_GE(r.nearest, 0);
    ASSERT_LT(r.nearest, r.branch_count);
    for (int s = 0; s < r.branch_count; ++s) {
      ASSERT_EQ(r.status[static_cast<size_t>(s)], BranchStatus::valid);
      expect_reaches(m, target, slot(r, s), o, arm.name + " pose " + std::to_string(k));
    }
    // The reported pose and residuals describe the nearest solution.
    ASSERT_LE((r.T_base_tool_solved.translation() - tool_pose(m, slot(r, r.nearest)).translation()).norm(), 1e-9);
    ASSERT_LE(r.position_residual_mm, o.position_tolerance_mm);
  }
  const double rate = static_cast<double>(solved) / n;
  RecordProperty("success_rate", std::to_string(rate));
  std::printf("[ %s ] %d / %d solved (%.3f %%), %.2f attempts a pose\n", arm.name.c_str(), solved, n, 100 * rate,
              static_cast<double>(attempts) / n);
  EXPECT_GE(rate, 0.999) << arm.name;
}

INSTANTIATE_TEST_SUITE_P(TestArms, NumericIkArms, ::testing::ValuesIn(testing::test_arms()),
                         [](const auto& param_info) { return param_info.param.name; });

TEST(NumericIk, DeterministicGivenTheSeed) {
  const RobotModel m = load_urdf_model(data_path("panda.urdf"));
  const NumericIk ik(m, deterministic(IkMode::full_pose));
  NumericIkWorkspace ws(m);
  std::mt19937_64 rng(5);
  const Eigen::VectorXd home = m.home();
  for (int k = 0; k < 200; ++k) {
    const Eigen::Isometry3d target = tool_pose(m, testing::random_config(m, rng));
    IkResult a, b;
    NumericIkStats sa, sb;
    ik.solve(target, as_span(home), ws, a, &sa);
    // Another solve in between must not leak state into the next.
    IkResult other;
    ik.solve(tool_pose(m, testing::random_config(m, rng)), as_span(home), ws, other);
    ik.solve(target, as_span(home), ws, b, &sb);
    ASSERT_EQ(sa.attempts, sb.attempts);
    ASSERT_EQ(sa.iterations, sb.iterations);
    ASSERT_EQ(a.branch_count, b.branch_count);
    ASSERT_EQ(std::memcmp(a.q.data(), b.q.data(), sizeof(a.q)), 0) << "pose " << k;
  }
}

TEST(NumericIk, NearSeedGivesTheNearbySolution) {
  // Teleoperation continuity: a seed 0.01 rad from a solution returns that solution, not
  // another branch. It is statistical, not guaranteed: near a singularity (e.g. a UR5 wrist at
  // q5 = pi) one LM step may cross into the flipped branch, and when the attempt from the seed
  // fails a random restart may land anywhere (for position + approach the roll is free).
  for (const char* file : {"ur5.urdf", "panda.urdf", "so101_class.urdf"}) {
    const RobotModel m = load_urdf_model(data_path(file));
    const NumericIk ik(m, deterministic(default_ik_mode(m)));
    NumericIkWorkspace ws(m);
    IkResult r;
    std::mt19937_64 rng(6);
    const int n = 1000;
    int near = 0;
    for (int k = 0; k < n; ++k) {
      const std::vector<double> q0 = testing::random_config(m, rng);
      std::vector<double> seed = q0;
      for (double& v : seed) v += std::uniform_real_distribution<double>(-0.01, 0.01)(rng);
      for (int i = 0; i < m.dof(); ++i)
        seed[static_cast<size_t>(i)] = std::clamp(seed[static_cast<size_t>(i)], m.actuated_joint(i).min, m.actuated_joint(i).max);
      ik.solve(tool_pose(m, q0), seed, ws, r);
      ASSERT_EQ(r.reachability, Reachability::exact) << file;
      double d = 0;
      for (int i = 0; i < m.dof(); ++i) d = std::max(d, std::abs(r.q[static_cast<size_t>(r.nearest)][static_cast<size_t>(i)] - seed[static_cast<size_t>(i)]));
      near += d < 0.1;
    }
    std::printf("[ %s ] %d / %d solutions within 0.1 rad of a seed 0.01 rad away\n", file, near, n);
    EXPECT_GE(near, 0.98 * n) << file;
  }
}

TEST(NumericIk, NearestOfSeveralSolutions) {
  const RobotModel m = load_urdf_model(data_path("ur5.urdf"));
  NumericIkOptions o = deterministic(IkMode::full_pose);
  o.max_solutions = kMaxIkBranches;
  o.max_attempts = 200;
  const NumericIk ik(m, o);
  NumericIkWorkspace ws(m);
  IkResult r;
  std::mt19937_64 rng(7);
  const Eigen::VectorXd home = m.home();
  int multi = 0;
  for (int k = 0; k < 50; ++k) {
    const Eigen::Isometry3d target = tool_pose(m, testing::random_config(m, rng));
    ik.solve(target, as_span(home), ws, r);
    ASSERT_EQ(r.reachability, Reachability::exact);
    multi += r.branch_count > 1;
    double dn = 0;
    for (int i = 0; i < 6; ++i) dn += std::pow(r.q[static_cast<size_t>(r.nearest)][static_cast<size_t>(i)] - home[i], 2);
    for (int s = 0; s < r.branch_count; ++s) {
      expect_reaches(m, target, slot(r, s), o, "multi");
      double ds = 0;
      for (int i = 0; i < 6; ++i) ds += std::pow(r.q[static_cast<size_t>(s)][static_cast<size_t>(i)] - home[i], 2);
      EXPECT_LE(dn, ds + 1e-12);
      for (int t = 0; t < s; ++t) {  // distinct
        double diff = 0;
        for (int i = 0; i < 6; ++i) diff = std::max(diff, std::abs(r.q[static_cast<size_t>(s)][static_cast<size_t>(i)] - r.q[static_cast<size_t>(t)][static_cast<size_t>(i)]));
        EXPECT_GT(diff, 1e-6);
      }
    }
  }
  EXPECT_GT(multi, 40);  // a UR5 pose has up to 8 branches (and more with +-360 limits)
}

TEST(NumericIk, AgreesWithTheClosedFormOnTheThesisArm) {
  // Every numeric solution of the DH thesis arm is one of the closed form's branches (mod 2 pi).
  const RobotModel m = thesis_6dof_model();
  const NumericIk ik(m, deterministic(IkMode::full_pose));
  const AnalyticIk cf(m);
  NumericIkWorkspace ws(m);
  IkResult rn, rc;
  std::mt19937_64 rng(8);
  const Eigen::VectorXd home = m.home();
  for (int k = 0; k < 1000; ++k) {
    const Eigen::Isometry3d target = tool_pose(m, testing::random_config(m, rng));
    ik.solve(target, as_span(home), ws, rn);
    ASSERT_EQ(rn.reachability, Reachability::exact);
    cf.solve(target, as_span(home), rc);
    const auto& qn = rn.q[static_cast<size_t>(rn.nearest)];
    double best = 1e9;
    for (int s = 0; s < rc.branch_count; ++s) {
      if (rc.status[static_cast<size_t>(s)] != BranchStatus::valid) continue;
      double d = 0;
      for (int i = 0; i < 6; ++i) d = std::max(d, std::abs(wrap_to_pi(qn[static_cast<size_t>(i)] - rc.q[static_cast<size_t>(s)][static_cast<size_t>(i)])));
      best = std::min(best, d);
    }
    // The pose tolerance (1e-4 mm, 1e-6 rad) maps to joint errors scaled by the conditioning;
    // near the wrist (q5 = 0) and elbow (q3 = 0, pi) singularities that bound grows without
    // limit, so compare there only where the arm is well conditioned. Wrong branches differ by O(1).
    const bool wrist_singular = std::abs(std::sin(qn[4])) < 0.05 || std::abs(std::sin(qn[2])) < 0.05;
    if (!wrist_singular) {
      EXPECT_LT(best, 1e-3) << "pose " << k;
    }
  }
}

TEST(NumericIk, PositionOnlyMode) {
  const RobotModel m = load_urdf_model(data_path("panda.urdf"));
  const NumericIkOptions o = deterministic(IkMode::position_only);
  const NumericIk ik(m, o);
  NumericIkWorkspace ws(m);
  IkResult r;
  std::mt19937_64 rng(9);
  const Eigen::VectorXd home = m.home();
  for (int k = 0; k < 500; ++k) {
    Eigen::Isometry3d target = tool_pose(m, testing::random_config(m, rng));
    target.linear() = Eigen::AngleAxisd(1.0 * k, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();  // ignored
    ik.solve(target, as_span(home), ws, r);
    ASSERT_EQ(r.reachability, Reachability::exact);
    EXPECT_EQ(r.orientation_residual_rad, 0.0);
    expect_reaches(m, target, slot(r, r.nearest), o, "position only");
  }
}

TEST(NumericIk, UnreachableTargetReportsTheBestAttempt) {
  const RobotModel m = load_urdf_model(data_path("ur5.urdf"));
  NumericIkOptions o = deterministic(IkMode::full_pose);
  o.max_attempts = 20;
  const NumericIk ik(m, o);
  NumericIkWorkspace ws(m);
  IkResult r;
  NumericIkStats st;
  Eigen::Isometry3d far = Eigen::Isometry3d::Identity();
  far.translation() << 3000, 0, 0;
  ik.solve(far, as_span(m.home()), ws, r, &st);
  EXPECT_EQ(r.reachability, Reachability::unreachable);
  EXPECT_EQ(r.nearest, -1);
  EXPECT_EQ(r.status[0], BranchStatus::unreachable);
  EXPECT_EQ(st.attempts, 20);
  // The best attempt stretches toward the target: about 3000 - reach (~1000 mm) away.
  EXPECT_GT(r.position_residual_mm, 1500);
  EXPECT_LT(r.position_residual_mm, 2300);
  EXPECT_NEAR((r.T_base_tool_solved.translation() - far.translation()).norm(), r.position_residual_mm, 1e-9);
}

TEST(NumericIk, TimeBudgetStopsTheSearch) {
  const RobotModel m = load_urdf_model(data_path("ur5.urdf"));
  NumericIkOptions o;
  o.time_budget_us = 300;
  o.max_attempts = 1000000;
  const NumericIk ik(m, o);
  NumericIkWorkspace ws(m);
  IkResult r;
  NumericIkStats st;
  Eigen::Isometry3d far = Eigen::Isometry3d::Identity();
  far.translation() << 3000, 0, 0;
  ik.solve(far, as_span(m.home()), ws, r, &st);
  EXPECT_TRUE(st.budget_exhausted);
  EXPECT_LT(st.attempts, 1000000);
  EXPECT_GE(st.elapsed_us, 300);
  EXPECT_LT(st.elapsed_us, 300 + 20000);  // one attempt past the budget at most (generous for CI)
}

TEST(NumericIk, RejectsBadOptions) {
  const RobotModel m = load_urdf_model(data_path("ur5.urdf"));
  auto message = [&](auto tweak) {
    NumericIkOptions o;
    tweak(o);
    try {
      NumericIk ik(m, o);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message([](NumericIkOptions& o) { o.max_attempts = 0; }).find("max_attempts"), std::string::npos);
  EXPECT_NE(message([](NumericIkOptions& o) { o.max_solutions = 9; }).find("max_solutions"), std::string::npos);
  EXPECT_NE(message([](NumericIkOptions& o) { o.position_tolerance_mm = -1; }).find("position_tolerance_mm"), std::string::npos);
  EXPECT_NE(message([](NumericIkOptions& o) { o.approach_axis_tool.setZero(); }).find("approach_axis_tool"), std::string::npos);
  EXPECT_NE(message([](NumericIkOptions& o) { o.time_budget_us = NAN; }).find("time_budget_us"), std::string::npos);
  EXPECT_EQ(message([](NumericIkOptions&) {}), "no error");
}

TEST(NumericIk, ModeNames) {
  for (IkMode m : {IkMode::full_pose, IkMode::position_only, IkMode::position_approach})
    EXPECT_EQ(ik_mode_from_string(to_string(m)), m);
  EXPECT_EQ(ik_mode_from_string("approach"), IkMode::position_approach);
  EXPECT_FALSE(ik_mode_from_string("sideways"));
}

TEST(IkSolver, PicksTheClosedFormForItsFamilyAndSaysSo) {
  const RobotModel t6 = thesis_6dof_model(), t5 = thesis_5dof_model();
  EXPECT_EQ(IkSolver(t6).method(), IkMethod::closed_form);
  EXPECT_EQ(IkSolver(t5).method(), IkMethod::closed_form);
  EXPECT_NE(IkSolver(t6).description().find("closed form"), std::string::npos);
  // Asking for another mode, or forbidding the closed form, goes numeric.
  EXPECT_EQ(IkSolver(t6, {IkMode::position_only, {}, true}).method(), IkMethod::numeric);
  EXPECT_EQ(IkSolver(t6, {std::nullopt, {}, false}).method(), IkMethod::numeric);
  const RobotModel ur5 = load_urdf_model(data_path("ur5.urdf"));
  const IkSolver s(ur5);
  EXPECT_EQ(s.method(), IkMethod::numeric);
  EXPECT_EQ(s.mode(), IkMode::full_pose);
  EXPECT_NE(s.description().find("numeric"), std::string::npos);
  const RobotModel so = load_urdf_model(data_path("so101_class.urdf"));
  EXPECT_EQ(IkSolver(so).mode(), IkMode::position_approach);
  // The URDF form of the thesis arm is not detected as the DH family: numeric, same answers.
  EXPECT_EQ(IkSolver(load_urdf_model(data_path("thesis_6dof.urdf"))).method(), IkMethod::numeric);
}

// One contract for every IK implementation behind the facade: each reported valid slot
// reproduces the target through FK, inside the limits, and `nearest` is one of them.
TEST(IkSolver, ContractHoldsForBothMethods) {
  struct Case {
    RobotModel model;
    IkSolverOptions options;
  };
  IkSolverOptions numeric_det;
  numeric_det.numeric = deterministic(IkMode::full_pose);
  std::vector<Case> cases;
  cases.push_back({thesis_6dof_model(), {}});
  cases.push_back({thesis_6dof_model(), {std::nullopt, numeric_det.numeric, false}});
  cases.push_back({load_urdf_model(data_path("ur5.urdf")), numeric_det});
  cases.push_back({load_urdf_model(data_path("panda.urdf")), numeric_det});
  for (Case& c : cases) {
    IkSolver solver(c.model, c.options);
    IkResult r;
    std::mt19937_64 rng(10);
    for (int k = 0; k < 300; ++k) {
      const Eigen::Isometry3d target = tool_pose(c.model, testing::random_config(c.model, rng));
      solver.solve(target, as_span(c.model.home()), r);
      ASSERT_EQ(r.reachability, Reachability::exact) << c.model.name() << " " << to_string(solver.method());
      ASSERT_EQ(r.dof, c.model.dof());
      ASSERT_EQ(r.status[static_cast<size_t>(r.nearest)], BranchStatus::valid);
      for (int s = 0; s < r.branch_count; ++s) {
        if (r.status[static_cast<size_t>(s)] != BranchStatus::valid) continue;
        const Eigen::Isometry3d T = tool_pose(c.model, slot(r, s));
        ASSERT_LE((T.translation() - target.translation()).norm(), 1e-4 * (1 + 1e-9));
        ASSERT_LE(rotation_distance_rad(T.linear(), target.linear()), 1.01e-6);
      }
    }
  }
}

}  // namespace
}  // namespace telearm
