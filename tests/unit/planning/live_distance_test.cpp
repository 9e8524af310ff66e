// The live clearance (CollisionChecker::live_distance, what the station's guard asks every
// control cycle) against the exact FCL distance on the full meshes: never more than it (the guard
// may stop early, never late), and not far below it (within the checker's live_error_mm(): the
// meshes' sphere covers' diameters), over seeded random SO-101 configurations among spheres and
// boxes.
#include "planning_test_support.hpp"

#include "telearm/model/builtin_models.hpp"
#include "telearm/model/urdf_import.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <iostream>
#include <random>

#ifndef TELEARM_PLANNING_SLOWDOWN
#define TELEARM_PLANNING_SLOWDOWN 1
#endif

namespace telearm::planning {
namespace {

TEST(LiveDistance, NeverExceedsTheExactDistanceOnTheSo101Meshes) {
  const RobotModel robot = load_urdf_model(builtin_model_urdf_path("so101"));
  const auto model = CollisionModel::build(robot);
  double coarse_error = 0;
  int coarse_triangles = 0, triangles = 0, spheres = 0;
  for (const CollisionLink& l : model->links())
    for (const CollisionBody& b : l.bodies) {
      if (b.kind != BodyKind::mesh) continue;
      ASSERT_TRUE(b.coarse) << b.source;
      coarse_error = std::max(coarse_error, b.coarse_error_mm);
      coarse_triangles += b.coarse_triangles;
      triangles += b.triangles;
      ASSERT_TRUE(b.spheres) << b.source;
      spheres += b.spheres->spheres();
    }
  EXPECT_LT(coarse_triangles, triangles / 2) << "the coarse meshes are what makes the live query fast";
  std::mt19937_64 rng(0x11fe);
  std::uniform_real_distribution<double> u(-1, 1);
  int compared = 0, near = 0;
  double worst_gap = 0, bound = 0;
  std::chrono::duration<double> live_time{0}, exact_time{0};
  // The exact distance on 400k triangles takes ~25 ms a query (~20x that under the sanitizers).
  const int scenes = TELEARM_PLANNING_SLOWDOWN > 1 ? 2 : 4;
  for (int scene_no = 0; scene_no < scenes; ++scene_no) {
    std::vector<Obstacle> scene;
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d c(200 + 150 * u(rng), 200 * u(rng), 150 + 120 * u(rng));
      if (k % 2 == 0) scene.push_back({"s" + std::to_string(k), SphereObstacle{c, 25 + 15 * u(rng)}});
      else scene.push_back({"b" + std::to_string(k), box_between(c - Eigen::Vector3d(30, 30, 30), c + Eigen::Vector3d(30, 30, 30))});
    }
    scene.push_back({"table", box_between(Eigen::Vector3d(-400, -400, -30), Eigen::Vector3d(400, 400, -8))});
    const CollisionChecker checker(model, scene);
    CheckerWorkspace ws(checker);
    // The scene pairs' bound: a mesh link's sphere diameter (the obstacles are primitives, exact).
    bound = 0;
    for (const CollisionLink& l : model->links())
      for (const CollisionBody& b : l.bodies)
        if (b.spheres) bound = std::max(bound, b.spheres->error_mm());
    EXPECT_GT(bound, 0) << "the SO-101's links are meshes: their sphere covers have an error";
    EXPECT_GE(checker.live_error_mm(), bound);
    for (int i = 0; i < 30; ++i) {
      Eigen::VectorXd q(robot.dof());
      for (int j = 0; j < robot.dof(); ++j)
        q[j] = std::uniform_real_distribution<double>(robot.actuated_joint(j).min, robot.actuated_joint(j).max)(rng);
      // The scene part only: the exact distance over the obstacles (live self pairs of two
      // meshes are contact checks, compared below through is_valid).
      const auto t0 = std::chrono::steady_clock::now();
      const Clearance live = checker.live_distance(as_span(q), ws);
      const auto t1 = std::chrono::steady_clock::now();
      const Clearance exact = checker.distance(as_span(q), ws);
      const auto t2 = std::chrono::steady_clock::now();
      live_time += t1 - t0;
      exact_time += t2 - t1;
      if (!live.pair.valid() || !exact.pair.valid()) continue;
      // The witness points are in the base frame: as far apart as the distance says (before the
      // live query's error bound is taken off), and on the obstacle for a sphere.
      for (const Clearance* c : {&live, &exact}) {
        if (c->contact) continue;
        const double gap = (c->point_a_mm - c->point_b_mm).norm();
        if (c == &exact) {
          EXPECT_NEAR(gap, c->distance_mm, 1e-3) << checker.describe(c->pair);
        } else {
          EXPECT_GE(gap + 1e-6, c->distance_mm) << checker.describe(c->pair);
        }
        const auto* s = c->pair.self() ? nullptr : std::get_if<SphereObstacle>(&scene[static_cast<size_t>(c->pair.obstacle)].shape);
        if (s) {
          EXPECT_NEAR((c->point_b_mm - s->center_mm).norm(), s->radius_mm, 1e-3) << checker.describe(c->pair);
        }
      }
      // The live answer covers the scene pairs exactly-or-lower and the self pairs of two meshes
      // by contact only, so it can only be compared where the exact closest pair is a scene one.
      if (exact.pair.self() && !exact.contact) continue;
      // ... and the live query leaves out the links no joint moves (the base on the table).
      if (model->links()[static_cast<size_t>(exact.pair.link_a)].depth == 0) continue;
      ++compared;
      EXPECT_LE(live.distance_mm, exact.distance_mm + 1e-6) << "scene " << scene_no << " q " << q.transpose() << ": live "
                                                            << checker.describe(live.pair) << " " << live.distance_mm << ", exact "
                                                            << checker.describe(exact.pair) << " " << exact.distance_mm;
      if (exact.distance_mm < 50) {
        ++near;
        worst_gap = std::max(worst_gap, exact.distance_mm - live.distance_mm);
      }
    }
  }
  EXPECT_GT(compared, 10 * scenes);
  EXPECT_GT(near, 5);
  EXPECT_LE(worst_gap, bound + 1e-6) << "the live distance is within its error bound of the exact one";
  std::cout << "live vs exact on the SO-101: " << compared << " compared (" << near << " within 50 mm), worst gap " << worst_gap
            << " mm (bound " << bound << ", coarse meshes' " << coarse_error << "), " << spheres << " spheres over " << triangles << " triangles, live "
            << live_time.count() * 1e3 << " ms, exact " << exact_time.count() * 1e3 << " ms in all\n";
}

}  // namespace
}  // namespace telearm::planning


namespace telearm::planning {
namespace {

// The jaw where it is: an obstacle just outside the closed jaw but where the open jaw reaches
// reads closer (or in contact) with the jaw open; the exact FCL distance with the checker's jaw
// set to each value (CheckerOptions::gripper_value) says the same independently.
TEST(LiveDistance, MeasuresTheJawWhereItIsCommanded) {
  const RobotModel robot = load_urdf_model(builtin_model_urdf_path("so101"));
  ASSERT_TRUE(robot.gripper());
  const GripperJoint& g = *robot.gripper();
  const auto model = CollisionModel::build(robot);
  const Eigen::VectorXd q = Eigen::VectorXd::Zero(robot.dof());
  // The jaw's sphere-cover point that moves most between closed and open: the tip.
  FkWorkspace fk(robot);
  forward_kinematics(robot, as_span(q), fk);
  std::vector<Eigen::Isometry3d> closed(static_cast<size_t>(model->bodies())), open(closed.size());
  model->body_poses(fk, g.min, closed);
  model->body_poses(fk, g.max, open);
  size_t k = 0;
  Eigen::Vector3d tip_open = Eigen::Vector3d::Zero(), tip_closed = Eigen::Vector3d::Zero();
  double moved = 0;
  for (const CollisionLink& l : model->links())
    for (const CollisionBody& b : l.bodies) {
      if (l.placement == LinkPlacement::jaw && b.spheres)
        for (const Eigen::Vector3d& c : b.spheres->centers_mm())
          if (const double m = (open[k] * c - closed[k] * c).norm(); m > moved) {
            moved = m;
            tip_open = open[k] * c;
            tip_closed = closed[k] * c;
          }
      ++k;
    }
  ASSERT_GT(moved, 20) << "the SO-101's jaw tip moves between closed and open";
  // A 4 mm ball on the open tip (overlapping it), and one 8 mm beyond it along the motion.
  const Eigen::Vector3d out = (tip_open - tip_closed).normalized();
  for (const double beyond_mm : {0.0, 8.0}) {
    const std::vector<Obstacle> scene = {{"pebble", SphereObstacle{tip_open + out * (beyond_mm + (beyond_mm > 0 ? 4 : 0)), 4}}};
    CheckerOptions at_closed, at_open;
    at_closed.gripper_value = g.min;
    at_open.gripper_value = g.max;
    const CollisionChecker checker(model, scene);  // its own jaw: closed (the minimum)
    const CollisionChecker exact_closed(model, scene, at_closed), exact_open(model, scene, at_open);
    CheckerWorkspace ws(checker), wc(exact_closed), wo(exact_open);
    const Clearance live_closed = checker.live_distance(as_span(q), ws);
    const Clearance live_closed_given = checker.live_distance(as_span(q), ws, g.min);
    const Clearance live_open = checker.live_distance(as_span(q), ws, g.max);
    const Clearance live_past_open = checker.live_distance(as_span(q), ws, g.max + 10);  // clamped to the limit
    const Clearance ex_closed = exact_closed.distance(as_span(q), wc), ex_open = exact_open.distance(as_span(q), wo);
    SCOPED_TRACE(beyond_mm);
    EXPECT_EQ(live_closed.distance_mm, live_closed_given.distance_mm) << "unset is the checker's gripper_value";
    EXPECT_EQ(live_open.distance_mm, live_past_open.distance_mm);
    // Independently: the exact distances say the pebble is outside the closed jaw, nearer the open one.
    ASSERT_FALSE(ex_closed.contact);
    ASSERT_GT(ex_closed.distance_mm, 5 + checker.live_error_mm());
    ASSERT_LT(ex_open.distance_mm, ex_closed.distance_mm);
    EXPECT_FALSE(live_closed.contact) << checker.describe(live_closed.pair);
    EXPECT_LT(live_open.distance_mm, live_closed.distance_mm);
    EXPECT_LE(live_open.distance_mm, ex_open.distance_mm + 1e-6);
    EXPECT_LE(live_closed.distance_mm, ex_closed.distance_mm + 1e-6);
    if (beyond_mm == 0) {
      EXPECT_TRUE(live_open.contact) << "the ball overlaps the open jaw's tip: " << live_open.distance_mm << " mm";
      EXPECT_EQ(live_open.distance_mm, 0);
    } else {
      EXPECT_FALSE(ex_open.contact);
    }
    std::cout << "pebble " << beyond_mm << " mm past the open tip: live closed " << live_closed.distance_mm << " open " << live_open.distance_mm
              << " mm; exact closed " << ex_closed.distance_mm << " open " << ex_open.distance_mm << " mm\n";
  }
}

}  // namespace
}  // namespace telearm::planning

namespace telearm::planning {
namespace {

// Self pairs of two meshes are measured through both sphere covers (not contact only): with no
// obstacle the live clearance is the self one, never above the exact BVH distance and at most
// live_error_mm() below it; at home the arm is not reported touching itself.
TEST(LiveDistance, SelfPairsOfMeshesAreMeasuredWithinTheBound) {
  const RobotModel robot = load_urdf_model(builtin_model_urdf_path("so101"));
  const CollisionChecker checker(CollisionModel::build(robot), {});
  CheckerWorkspace ws(checker);
  const Eigen::VectorXd home = Eigen::VectorXd::Zero(robot.dof());
  const Clearance at_home = checker.live_distance(as_span(home), ws);
  EXPECT_FALSE(at_home.contact) << checker.describe(at_home.pair);
  std::mt19937_64 rng(0x5e1f);
  const int n = TELEARM_PLANNING_SLOWDOWN > 1 ? 4 : 12;
  int measured = 0;
  for (int i = 0; i < n; ++i) {
    Eigen::VectorXd q(robot.dof());
    for (int j = 0; j < robot.dof(); ++j) q[j] = std::uniform_real_distribution<double>(robot.actuated_joint(j).min, robot.actuated_joint(j).max)(rng);
    const Clearance live = checker.live_distance(as_span(q), ws);
    const Clearance exact = checker.distance(as_span(q), ws);
    if (!exact.pair.valid()) continue;
    ++measured;
    EXPECT_LE(live.distance_mm, exact.distance_mm + 1e-6) << checker.describe(live.pair) << " vs " << checker.describe(exact.pair);
    EXPECT_GE(live.distance_mm, exact.distance_mm - checker.live_error_mm() - 1e-6) << checker.describe(live.pair) << " vs " << checker.describe(exact.pair);
  }
  EXPECT_GT(measured, n / 2);
}

}  // namespace
}  // namespace telearm::planning
