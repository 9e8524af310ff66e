// The seeded random-scene sweep (label: planning): 30 scenes of 1-8 spheres and boxes around the
// thesis 5-DOF arm, random valid start and goal; every returned path starts and ends where it was
// asked to and is collision-free at every 0.1 deg of its timed trajectory, checked through FCL
// alone (the planner checks at 1 deg, with our capsule code).
#include "planning_test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>

namespace telearm::planning {
namespace {

using test::deg;

std::vector<Obstacle> random_scene(std::mt19937_64& rng, int n, const CollisionModel& model, const std::vector<Eigen::VectorXd>& keep_free) {
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Obstacle> scene;
  while (static_cast<int>(scene.size()) < n) {
    // Within the arm's reach (~400 mm), off its base column.
    const double r = 120 + 260 * u(rng), az = 2 * M_PI * u(rng);
    const Eigen::Vector3d c(r * std::cos(az), r * std::sin(az), -150 + 450 * u(rng));
    Obstacle o;
    if (u(rng) < 0.5) o.shape = SphereObstacle{c, 20 + 40 * u(rng)};
    else {
      const Eigen::Vector3d half(15 + 35 * u(rng), 15 + 35 * u(rng), 15 + 35 * u(rng));
      o.shape = box_between(c - half, c + half);
    }
    // Start and goal must stay free of it (with room to leave).
    CheckerOptions margin;
    margin.padding_mm = 10;
    const CollisionChecker alone(std::shared_ptr<const CollisionModel>(&model, [](const CollisionModel*) {}), {o}, margin);
    CheckerWorkspace ws(alone);
    if (std::all_of(keep_free.begin(), keep_free.end(), [&](const Eigen::VectorXd& q) { return alone.is_valid(as_span(q), ws); }))
      scene.push_back(std::move(o));
  }
  return scene;
}

TEST(PlannerRandomScenes, EveryReturnedPathIsValidAtTheFinerStep) {
  const auto model = CollisionModel::build(thesis_5dof_model());
  std::mt19937_64 rng(171);
  int ok = 0, blocked_direct = 0, disconnected = 0;
  Planner empty_planner(std::make_shared<const CollisionChecker>(model, std::vector<Obstacle>{}));
  std::vector<double> times_ms;
  const int scenes = 30;
  for (int s = 0; s < scenes; ++s) {
    // Starts and goals 10 mm clear of self-contact (the obstacles keep 10 mm from them too).
    CheckerOptions margin;
    margin.padding_mm = 10;
    const CollisionChecker free_space(model, {}, margin);
    CheckerWorkspace ws(free_space);
    // Self-collision splits this arm's joint box into regions (the hand cannot pass through the
    // upper arm, and no joint wraps): start and goal are drawn until they are connected without
    // obstacles, so a failure below is the obstacles' doing.
    Eigen::VectorXd start, goal;
    for (;;) {
      do start = test::random_q(model->robot(), rng);
      while (!free_space.is_valid(as_span(start), ws));
      do goal = test::random_q(model->robot(), rng);
      while (!free_space.is_valid(as_span(goal), ws));
      PlanRequest probe;
      probe.start = start;
      probe.goal_q = goal;
      probe.time_budget_s = 0.5;
      if (empty_planner.plan(probe).status == PlanStatus::ok) break;
      ++disconnected;
    }
    const int n = 1 + static_cast<int>(rng() % 8);
    auto checker = std::make_shared<const CollisionChecker>(model, random_scene(rng, n, *model, {start, goal}));
    Planner planner(checker);
    blocked_direct += !planner.path_valid({start, goal}, 0.1 * deg);
    PlanRequest request;
    request.start = start;
    request.goal_q = goal;
    request.time_budget_s = 2;
    request.seed = static_cast<std::uint32_t>(s + 1);
    const PlanResult r = planner.plan(request);
    ASSERT_TRUE(r.status == PlanStatus::ok || r.status == PlanStatus::no_path) << "scene " << s << ": " << r.message;
    if (r.status != PlanStatus::ok) continue;
    ++ok;
    times_ms.push_back(r.planning_time_s * 1e3);
    EXPECT_EQ(r.waypoints.front(), start) << "scene " << s;
    EXPECT_EQ(r.waypoints.back(), goal) << "scene " << s;
    EXPECT_LT((r.trajectory.sample(0.0) - start).norm(), 1e-12);
    EXPECT_LT((r.trajectory.sample(r.trajectory.duration()) - goal).norm(), 1e-9);
    const CollisionChecker fcl_only = test::fcl_only(*checker);
    const auto v = test::verify_trajectory(fcl_only, r.trajectory, planner, 0.1 * deg, false);
    EXPECT_EQ(v.invalid, 0) << "scene " << s << " (" << n << " obstacles): " << v.first_problem;
  }
  std::sort(times_ms.begin(), times_ms.end());
  std::cout << ok << "/" << scenes << " planned (" << blocked_direct << " with the straight move blocked; " << disconnected
            << " start/goal pairs redrawn as disconnected without obstacles); planning time p50 "
            << (times_ms.empty() ? 0 : times_ms[times_ms.size() / 2]) << " ms, max " << (times_ms.empty() ? 0 : times_ms.back()) << " ms\n";
  EXPECT_GE(ok, scenes * 9 / 10) << "the scenes leave room around start and goal";
  EXPECT_GE(blocked_direct, scenes / 4) << "enough scenes need a detour";
}

}  // namespace
}  // namespace telearm::planning
