// The planner: the thesis obstacle case (a keep-out sphere between two tool poses) planned
// around and every timed state collision-free at a finer step against FCL alone; refusals
// (self-colliding goal, colliding start, bad requests); a mesh box blocking like the box; a
// plan that cannot succeed failing within its budget; the other planners by name; the SO-101
// with its STL meshes; determinism for a seed.
#include "planning_test_support.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <random>

#ifndef TELEARM_PLANNING_SLOWDOWN
#define TELEARM_PLANNING_SLOWDOWN 1
#endif

namespace telearm::planning {
namespace {

using test::deg;
using test::verify_trajectory;

struct ObstacleCase {
  std::shared_ptr<const CollisionModel> model = CollisionModel::build(thesis_5dof_model());
  Eigen::VectorXd q_start = test::degrees({-40, 40, 60, 40, 0}), q_far = test::degrees({40, 40, 60, 40, 0});
  Eigen::Vector3d centre = tool_pose(model->robot(), as_span(test::degrees({0, 40, 60, 40, 0}))).translation();
  std::vector<Obstacle> scene{{"keep-out", SphereObstacle{centre, 50}}};
};

TEST(Planner, GoesAroundTheKeepOutSphereToTheFarPose) {
  ObstacleCase c;
  auto checker = std::make_shared<const CollisionChecker>(c.model, c.scene);
  Planner planner(checker);
  const CollisionChecker fcl_only = test::fcl_only(*checker);
  CheckerWorkspace ws(fcl_only);
  ASSERT_TRUE(fcl_only.is_valid(as_span(c.q_start), ws));
  ASSERT_TRUE(fcl_only.is_valid(as_span(c.q_far), ws));
  EXPECT_FALSE(planner.path_valid({c.q_start, c.q_far}, 0.1 * deg)) << "the straight joint move must hit the sphere (else the case is void)";
  EXPECT_GT(planner.padding_mm(), 3);
  EXPECT_LT(planner.padding_mm(), 8);

  PlanRequest request;
  request.start = c.q_start;
  const Eigen::Isometry3d far = tool_pose(c.model->robot(), as_span(c.q_far));
  request.goal_pose = far;
  const PlanResult r = planner.plan(request);
  ASSERT_EQ(r.status, PlanStatus::ok) << r.message;
  EXPECT_GE(r.goals_valid, 1);
  EXPECT_LE(r.goals_valid, r.goals_tried);
  ASSERT_GE(r.waypoints.size(), 3u) << "a detour has at least one corner";
  EXPECT_EQ(r.waypoints.front(), c.q_start);
  // The far pose: the tool point and (five joints) the approach axis.
  const Eigen::Isometry3d reached = tool_pose(c.model->robot(), as_span(r.waypoints.back()));
  EXPECT_LT((reached.translation() - far.translation()).norm(), 1e-3);
  EXPECT_LT((reached.linear().col(2) - far.linear().col(2)).norm(), 1e-6);
  const auto v = verify_trajectory(fcl_only, r.trajectory, planner, 0.1 * deg);
  EXPECT_EQ(v.invalid, 0) << v.first_problem;
  EXPECT_GT(v.samples, 500);
  EXPECT_GT(v.min_clearance_mm, 0);
  EXPECT_LT((r.trajectory.sample(r.trajectory.duration()) - r.waypoints.back()).norm(), 1e-9);
  std::cout << "obstacle case: " << r.message << ", planned in " << r.planning_time_s * 1e3 << " ms (solve " << r.solve_time_s * 1e3
            << " ms, " << r.checks << " checks), min clearance along it " << v.min_clearance_mm << " mm\n";
}

TEST(Planner, SmoothedPathIsStillCollisionFree) {
  ObstacleCase c;
  auto checker = std::make_shared<const CollisionChecker>(c.model, c.scene);
  Planner planner(checker);
  PlanRequest request;
  request.start = c.q_start;
  request.goal_q = c.q_far;
  request.smooth = true;
  const PlanResult smooth = planner.plan(request);
  ASSERT_EQ(smooth.status, PlanStatus::ok) << smooth.message;
  request.smooth = false;
  const PlanResult plain = planner.plan(request);
  EXPECT_GT(smooth.waypoints.size(), plain.waypoints.size()) << "B-spline smoothing subdivides the corners";
  const auto v = verify_trajectory(test::fcl_only(*checker), smooth.trajectory, planner, 0.1 * deg, false);
  EXPECT_EQ(v.invalid, 0) << v.first_problem;
  EXPECT_EQ(smooth.waypoints.back(), c.q_far);
}

TEST(Planner, SameSeedSamePlan) {
  ObstacleCase c;
  Planner planner(std::make_shared<const CollisionChecker>(c.model, c.scene));
  PlanRequest request;
  request.start = c.q_start;
  request.goal_q = c.q_far;
  request.seed = 7;
  const PlanResult a = planner.plan(request), b = planner.plan(request);
  ASSERT_EQ(a.status, PlanStatus::ok) << a.message;
  ASSERT_EQ(a.waypoints.size(), b.waypoints.size());
  for (size_t i = 0; i < a.waypoints.size(); ++i) EXPECT_EQ(a.waypoints[i], b.waypoints[i]);
}

TEST(Planner, EveryNamedAlgorithmFindsTheDetour) {
  ObstacleCase c;
  auto checker = std::make_shared<const CollisionChecker>(c.model, c.scene);
  Planner planner(checker);
  const CollisionChecker fcl_only = test::fcl_only(*checker);
  for (const std::string& name : planner_names()) {
    PlanRequest request;
    request.start = c.q_start;
    request.goal_q = c.q_far;
    request.algorithm = name;
    // RRT* rewires (many motion checks an iteration) and takes its whole budget; the sanitizers
    // slow every check ~20x (TELEARM_PLANNING_SLOWDOWN, tests/unit/planning/CMakeLists.txt).
    request.time_budget_s = (name == "rrt_star" ? 1.0 : 2.0) * TELEARM_PLANNING_SLOWDOWN;
    const PlanResult r = planner.plan(request);
    ASSERT_EQ(r.status, PlanStatus::ok) << name << ": " << r.message;
    EXPECT_EQ(r.waypoints.back(), c.q_far) << name;
    const auto v = verify_trajectory(fcl_only, r.trajectory, planner, 0.1 * deg);
    EXPECT_EQ(v.invalid, 0) << name << ": " << v.first_problem;
  }
}

TEST(Planner, SelfCollidingGoalIsRefused) {
  const auto model = CollisionModel::build(thesis_5dof_model());
  Planner planner(std::make_shared<const CollisionChecker>(model, std::vector<Obstacle>{}));
  // A folded configuration, found by search and confirmed by the test's own segment geometry.
  std::mt19937_64 rng(161);
  FkWorkspace fk(model->robot());
  Eigen::VectorXd goal;
  for (int k = 0; k < 100000 && goal.size() == 0; ++k) {
    const Eigen::VectorXd q = test::random_q(model->robot(), rng);
    forward_kinematics(model->robot(), as_span(q), fk);
    if (test::segment_gap(fk.T_base_link[1].translation(), fk.T_base_link[2].translation(), fk.T_base_link[5].translation(),
                          fk.T_base_tool.translation()) < 20)
      goal = q;
  }
  ASSERT_EQ(goal.size(), 5);
  PlanRequest request;
  request.start = model->robot().home();
  request.goal_q = goal;
  const PlanResult r = planner.plan(request);
  EXPECT_EQ(r.status, PlanStatus::goal_invalid);
  EXPECT_EQ(r.message, "goal: self-collision: link 'shoulder' and link 'tool_roll'");
  EXPECT_TRUE(r.waypoints.empty());
}

TEST(Planner, CollidingStartNamesThePair) {
  ObstacleCase c;
  Planner planner(std::make_shared<const CollisionChecker>(c.model, c.scene));
  PlanRequest request;
  request.start = test::degrees({0, 40, 60, 40, 0});  // the tool in the sphere's centre
  request.goal_q = c.q_far;
  const PlanResult r = planner.plan(request);
  EXPECT_EQ(r.status, PlanStatus::start_invalid);
  EXPECT_EQ(r.message.rfind("start: collision: link '", 0), 0u) << r.message;
  EXPECT_NE(r.message.find("and obstacle 'keep-out'"), std::string::npos) << r.message;
  EXPECT_EQ(r.start_why.kind, Invalidity::Kind::scene_collision);
}

TEST(Planner, BadRequestsSayWhatWasExpected) {
  ObstacleCase c;
  Planner planner(std::make_shared<const CollisionChecker>(c.model, c.scene));
  auto status_of = [&](PlanRequest r) {
    const PlanResult p = planner.plan(r);
    return std::string(to_string(p.status)) + ": " + p.message;
  };
  PlanRequest r;
  r.start = c.q_start;
  r.goal_q = c.q_far;
  r.algorithm = "astar";
  EXPECT_EQ(status_of(r), "bad_request: unknown algorithm 'astar': expected one of [\"rrt_connect\", \"rrt_star\", \"prm\", \"kpiece\"]");
  r.algorithm = "rrt_connect";
  r.time_budget_s = 0;
  EXPECT_EQ(status_of(r), "bad_request: time_budget_s must be a finite number > 0, got 0");
  r.time_budget_s = 1;
  r.start = Eigen::VectorXd::Zero(6);
  EXPECT_EQ(status_of(r), "bad_request: start: expected 5 joint values, got 6");
  r.start = c.q_start;
  r.goal_pose = Eigen::Isometry3d::Identity();
  EXPECT_EQ(status_of(r), "bad_request: expected exactly one goal: joint values (goal_q) or a tool pose (goal_pose)");
  r.goal_q.reset();
  r.goal_pose->translation() = Eigen::Vector3d(2000, 0, 0);  // out of reach
  EXPECT_EQ(status_of(r).rfind("goal_invalid: goal pose: no IK solution", 0), 0u) << status_of(r);
  r.goal_pose.reset();
  r.goal_q = test::degrees({0, 40, 60, 40, 200});
  EXPECT_EQ(status_of(r), "goal_invalid: goal: joint 4 (tool_roll) at 3.4907 is outside its limits [-3.1416, 3.1416]");
}

TEST(Planner, MeshBoxBlocksLikeThePrimitiveBox) {
  const auto model = CollisionModel::build(thesis_5dof_model());
  const Eigen::VectorXd start = test::degrees({-50, 30, 70, 30, 0}), goal = test::degrees({50, 30, 70, 30, 0});
  const Eigen::Vector3d mid = tool_pose(model->robot(), as_span(test::degrees({0, 30, 70, 30, 0}))).translation();
  const BoxObstacle box = box_between(mid - Eigen::Vector3d(40, 40, 40), mid + Eigen::Vector3d(40, 40, 40));
  auto solid = std::make_shared<const CollisionChecker>(model, std::vector<Obstacle>{{"box", box}});
  auto mesh = std::make_shared<const CollisionChecker>(model, std::vector<Obstacle>{{"mesh", box_as_mesh(box)}});
  Planner with_solid(solid), with_mesh(mesh);
  EXPECT_FALSE(with_solid.path_valid({start, goal}, 0.1 * deg));
  EXPECT_FALSE(with_mesh.path_valid({start, goal}, 0.1 * deg)) << "the mesh blocks the straight move as the box does";
  PlanRequest request;
  request.start = start;
  request.goal_q = goal;
  const PlanResult r = with_mesh.plan(request);
  ASSERT_EQ(r.status, PlanStatus::ok) << r.message;
  // Planned around the mesh, checked against the solid box (FCL, another shape type).
  const CollisionChecker solid_fcl = test::fcl_only(*solid);
  const auto v = verify_trajectory(solid_fcl, r.trajectory, with_solid, 0.1 * deg);
  EXPECT_EQ(v.invalid, 0) << v.first_problem;
}

TEST(Planner, EnclosedGoalReturnsNoPathWithinItsBudget) {
  // The arm's joints narrowed to a thin tube (+-2 deg) around one shape, the base free over
  // +-60 deg: every way from base -40 to +40 deg passes base 0, where the sphere sits on the
  // tool. The goal is valid but enclosed.
  const Eigen::VectorXd centre = test::degrees({0, 40, 60, 40, 0});
  Eigen::VectorXd lo = centre.array() - 2 * deg, hi = centre.array() + 2 * deg;
  lo[0] = -60 * deg;
  hi[0] = 60 * deg;
  const auto model = CollisionModel::build(thesis_5dof_model().with_narrowed_limits(lo, hi));
  const Eigen::Vector3d p = tool_pose(model->robot(), as_span(centre)).translation();
  auto checker = std::make_shared<const CollisionChecker>(model, std::vector<Obstacle>{{"ball", SphereObstacle{p, 50}}});
  // The wall in configuration space, seen directly: every configuration at base 0 collides.
  CheckerWorkspace ws(*checker);
  std::mt19937_64 rng(162);
  for (int k = 0; k < 2000; ++k) {
    Eigen::VectorXd q = test::random_q(model->robot(), rng);
    q[0] = 0;
    ASSERT_FALSE(checker->is_valid(as_span(q), ws)) << q.transpose();
  }
  Planner planner(checker);
  PlanRequest request;
  request.start = centre;
  request.start[0] = -40 * deg;
  request.goal_q = centre;
  (*request.goal_q)[0] = 40 * deg;
  request.time_budget_s = 0.5;
  const auto t0 = std::chrono::steady_clock::now();
  const PlanResult r = planner.plan(request);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(r.status, PlanStatus::no_path) << r.message;
  EXPECT_EQ(r.message.rfind("no path found within 0.500 s (rrt_connect", 0), 0u) << r.message;
  EXPECT_TRUE(r.waypoints.empty());
  EXPECT_GE(took, 0.5 * 0.95);
  EXPECT_LT(took, 0.5 + 0.5) << "the budget plus slack for a busy machine";
}

TEST(Planner, So101WithItsMeshesPlansASimpleMove) {
  const RobotModel robot = load_urdf_model(builtin_model_urdf_path("so101"));
  CollisionModelOptions options;
  options.mesh_dir = builtin_models_dir() + "/so101";
  const auto model = CollisionModel::build(robot, options);
  // A ball where the tool passes at the middle of a base sweep: the straight move is blocked.
  const Eigen::VectorXd start = test::degrees({-50, -30, 40, 50, 0}), goal = test::degrees({50, -30, 40, 50, 0});
  const Eigen::Vector3d mid = tool_pose(robot, as_span(test::degrees({0, -30, 40, 50, 0}))).translation();
  auto checker = std::make_shared<const CollisionChecker>(model, std::vector<Obstacle>{{"ball", SphereObstacle{mid, 25}}});
  Planner planner(checker);
  EXPECT_FALSE(planner.path_valid({start, goal}, 0.5 * deg)) << "the straight move must hit the ball (else the case is void)";
  PlanRequest request;
  request.start = start;
  request.goal_q = goal;
  request.time_budget_s = 5;
  const PlanResult r = planner.plan(request);
  ASSERT_EQ(r.status, PlanStatus::ok) << r.message;
  EXPECT_EQ(r.waypoints.back(), goal);
  // (Distances between 400k-triangle meshes are slow: validity only, no clearance figures.)
  const auto v = verify_trajectory(*checker, r.trajectory, planner, 0.1 * deg, false);
  EXPECT_EQ(v.invalid, 0) << v.first_problem;
  std::cout << "so101: " << r.message << " in " << r.planning_time_s * 1e3 << " ms (" << r.checks << " checks), padding "
            << planner.padding_mm() << " mm\n";
}

TEST(TimedPath, FollowsTheWaypointsUnderTheLimits) {
  const std::vector<Eigen::VectorXd> w = {test::degrees({0, 0, 0}), test::degrees({30, -10, 5}), test::degrees({30, 40, 5}),
                                          test::degrees({-20, 0, 0})};
  const Eigen::Vector3d v_max(1, 2, 0.5), a_max(4, 3, 2);
  const TimedPath path(w, v_max, a_max);
  ASSERT_EQ(path.segments(), 3);
  Eigen::VectorXd q(3), qd(3), qdd(3);
  const double dt = 1e-3;
  double t = 0;
  std::vector<double> nearest(w.size(), INFINITY);
  Eigen::VectorXd prev = w[0];
  for (; t <= path.duration() + 1e-12; t += dt) {
    path.sample(t, q, qd, qdd);
    for (int j = 0; j < 3; ++j) {
      ASSERT_LE(std::abs(qd[j]), v_max[j] * (1 + 1e-9));
      ASSERT_LE(std::abs(qdd[j]), a_max[j] * (1 + 1e-9));
    }
    // On the polyline: within the current segment's straight line.
    ASSERT_LE((q - prev).cwiseAbs().maxCoeff(), v_max.maxCoeff() * dt * (1 + 1e-6));
    prev = q;
    for (size_t i = 0; i < w.size(); ++i) nearest[i] = std::min(nearest[i], (q - w[i]).norm());
  }
  // At rest at each waypoint: a 1 ms sample lands within a_max dt^2 of it.
  for (size_t i = 0; i < w.size(); ++i) EXPECT_LT(nearest[i], 1e-5) << "waypoint " << i;
  EXPECT_LT((path.sample(path.duration()) - w.back()).norm(), 1e-12);
}

}  // namespace
}  // namespace telearm::planning
