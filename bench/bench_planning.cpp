// Collision checks and motion planning (src/telearm/planning, docs/planning.md).
//   collision/check/ours/scene:K   is_valid for the thesis 5-DOF arm among 8 primitives (K = 0:
//                                  4 spheres + 4 axis-aligned boxes, 1: 8 spheres, 2: 8 boxes),
//                                  capsule-sphere pairs through our capsule clearance code
//   collision/check/fcl/scene:K    the same checks, every pair through FCL (the peer, same binary)
//   collision/distance/fcl   the closest distance with witness points (FCL), same scenes
//   collision/live/so101/K   the station's clearance guard query (live_distance: our own
//                            primitive distances and sphere-covered meshes, no allocation, fixed
//                            links out) for the SO-101 among 4 primitives and a table (K = 1) or
//                            the 4 primitives alone (K = 0)
//   collision/live_fcl/so101/K  the FCL path it replaced (own_live_code = false: coarse meshes,
//                            mesh self pairs by contact; allocates), same scenes (the peer)
//   collision/live/thesis, collision/live_fcl/thesis  the same two for the thesis 5-DOF arm
//                            (capsules) among a sphere, a box, a cylinder and a mesh (8 scenes)
//   collision/exact/so101/K  the exact distance on the full meshes, same scenes (the peer)
//   planning/<arm>           RRT-Connect over seeded random scenes of 1-8 spheres and boxes (start
//                            and goal drawn until connected without obstacles, obstacles kept 10 mm
//                            off both): counters p50_ms, p95_ms, success (fraction), scenes
// Every generator is seeded: the scenes are the same in every run.
#include "telearm/model/builtin_models.hpp"
#include "telearm/model/urdf_import.hpp"
#include "telearm/planning/planner.hpp"

#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <random>
#include <span>
#include <string>
#include <vector>

namespace {

using namespace telearm;
using namespace telearm::planning;

Eigen::VectorXd random_q(const RobotModel& m, std::mt19937_64& rng) {
  Eigen::VectorXd q(m.dof());
  for (int j = 0; j < m.dof(); ++j) q[j] = std::uniform_real_distribution<double>(m.actuated_joint(j).min, m.actuated_joint(j).max)(rng);
  return q;
}

// The arm's reach from the base (an upper bound: every row's offsets and the tool summed), mm.
double reach_mm(const RobotModel& m) {
  double r = m.T_flange_tool().translation().norm();
  for (const Joint& j : m.joints()) r += j.T_before.translation().norm() + j.T_after.translation().norm();
  return r;
}

Obstacle random_obstacle(std::mt19937_64& rng, double reach, bool axis_aligned_box, int kind) {
  std::uniform_real_distribution<double> u(0, 1);
  const double r = (0.3 + 0.65 * u(rng)) * reach, az = 2 * M_PI * u(rng);
  const Eigen::Vector3d c(r * std::cos(az), r * std::sin(az), (-0.35 + 1.1 * u(rng)) * reach);
  Obstacle o;
  if (kind == 0) {
    o.shape = SphereObstacle{c, (0.05 + 0.1 * u(rng)) * reach};
  } else {
    const Eigen::Vector3d half = reach * Eigen::Vector3d(0.04 + 0.09 * u(rng), 0.04 + 0.09 * u(rng), 0.04 + 0.09 * u(rng));
    BoxObstacle b = box_between(c - half, c + half);
    if (!axis_aligned_box) b.T_base_box.linear() = Eigen::AngleAxisd(u(rng) * M_PI, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    o.shape = b;
  }
  return o;
}

// --- collision checks --------------------------------------------------------------------------

// kind: 0 four spheres and four boxes, 1 eight spheres, 2 eight boxes.
struct CheckRig {
  std::shared_ptr<const CollisionModel> model = CollisionModel::build(thesis_5dof_model());
  std::vector<std::vector<Obstacle>> scenes;
  std::vector<Eigen::VectorXd> qs;
  explicit CheckRig(int kind) {
    std::mt19937_64 rng(181);
    const double reach = reach_mm(model->robot());
    for (int s = 0; s < 16; ++s) {
      std::vector<Obstacle> scene;
      for (int i = 0; i < 8; ++i) scene.push_back(random_obstacle(rng, reach, true, kind == 0 ? i % 2 : kind - 1));
      scenes.push_back(std::move(scene));
    }
    for (int k = 0; k < 4096; ++k) qs.push_back(random_q(model->robot(), rng));
  }
};
const CheckRig& check_rig(int kind) {
  static const CheckRig rigs[3] = {CheckRig(0), CheckRig(1), CheckRig(2)};
  return rigs[kind];
}

void BM_check(benchmark::State& state, bool own) {
  const CheckRig& rig = check_rig(static_cast<int>(state.range(0)));
  CheckerOptions options;
  options.own_capsule_code = own;
  std::vector<std::unique_ptr<CollisionChecker>> checkers;
  for (const auto& scene : rig.scenes) checkers.push_back(std::make_unique<CollisionChecker>(rig.model, scene, options));
  CheckerWorkspace ws(*checkers[0]);
  size_t k = 0;
  long long valid = 0;
  for (auto _ : state) {
    const CollisionChecker& c = *checkers[(k / 256) % checkers.size()];
    valid += c.is_valid(as_span(rig.qs[k % rig.qs.size()]), ws);
    ++k;
  }
  state.SetItemsProcessed(static_cast<int64_t>(k));
  state.counters["checks_per_s"] = benchmark::Counter(static_cast<double>(k), benchmark::Counter::kIsRate);
  state.counters["valid_fraction"] = static_cast<double>(valid) / static_cast<double>(std::max<size_t>(k, 1));
}

void BM_distance(benchmark::State& state) {
  const CheckRig& rig = check_rig(0);
  std::vector<std::unique_ptr<CollisionChecker>> checkers;
  for (const auto& scene : rig.scenes) checkers.push_back(std::make_unique<CollisionChecker>(rig.model, scene));
  CheckerWorkspace ws(*checkers[0]);
  size_t k = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(checkers[(k / 256) % checkers.size()]->distance(as_span(rig.qs[k % rig.qs.size()]), ws));
    ++k;
  }
  state.counters["queries_per_s"] = benchmark::Counter(static_cast<double>(k), benchmark::Counter::kIsRate);
}

// The SO-101 (its ~400k-triangle meshes) among primitives near its workspace, with and without
// a table under it: what the control loop pays for the clearance guard every cycle.
struct So101Rig {
  std::shared_ptr<const CollisionModel> model = CollisionModel::build(load_urdf_model(builtin_model_urdf_path("so101")));
  std::vector<std::vector<Obstacle>> scenes[2];
  std::vector<Eigen::VectorXd> qs;
  So101Rig() {
    std::mt19937_64 rng(1015);
    std::uniform_real_distribution<double> u(-1, 1);
    for (int s = 0; s < 8; ++s) {
      std::vector<Obstacle> scene;
      for (int k = 0; k < 4; ++k) {
        const Eigen::Vector3d c(200 + 150 * u(rng), 200 * u(rng), 150 + 120 * u(rng));
        if (k % 2 == 0) scene.push_back({"s", SphereObstacle{c, 25 + 15 * u(rng)}});
        else scene.push_back({"b", box_between(c - Eigen::Vector3d(30, 30, 30), c + Eigen::Vector3d(30, 30, 30))});
      }
      scenes[0].push_back(scene);
      scene.push_back({"table", box_between(Eigen::Vector3d(-400, -400, -30), Eigen::Vector3d(400, 400, -8))});
      scenes[1].push_back(scene);
    }
    for (int k = 0; k < 512; ++k) qs.push_back(random_q(model->robot(), rng));
  }
};
const So101Rig& so101_rig() {
  static const So101Rig rig;
  return rig;
}

enum class Query { live, live_fcl, exact };

void BM_so101_distance(benchmark::State& state, Query query) {
  const So101Rig& rig = so101_rig();
  const bool live = query != Query::exact;
  CheckerOptions o;
  o.own_live_code = query != Query::live_fcl;
  std::vector<std::unique_ptr<CollisionChecker>> checkers;
  for (const auto& scene : rig.scenes[state.range(0)]) checkers.push_back(std::make_unique<CollisionChecker>(rig.model, scene, o));
  CheckerWorkspace ws(*checkers[0]);
  size_t k = 0;
  for (auto _ : state) {
    const CollisionChecker& c = *checkers[(k / 64) % checkers.size()];
    const std::span<const double> q = as_span(rig.qs[k % rig.qs.size()]);
    benchmark::DoNotOptimize(live ? c.live_distance(q, ws) : c.distance(q, ws));
    ++k;
  }
  state.counters["queries_per_s"] = benchmark::Counter(static_cast<double>(k), benchmark::Counter::kIsRate);
}

// The thesis 5-DOF arm (capsules) among a sphere, a box, a cylinder and a mesh (a box's
// triangles), 8 seeded scenes around its workspace.
void BM_thesis_live(benchmark::State& state, bool own) {
  static const auto model = CollisionModel::build(thesis_5dof_model());
  CheckerOptions o;
  o.own_live_code = own;
  std::mt19937_64 rng(0x7e515);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<std::unique_ptr<CollisionChecker>> checkers;
  for (int s = 0; s < 8; ++s) {
    const auto centre = [&] { return Eigen::Vector3d(300 * u(rng), 300 * u(rng), 200 + 150 * u(rng)); };
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = centre();
    T.linear() = Eigen::AngleAxisd(u(rng) * M_PI, Eigen::Vector3d(u(rng), u(rng), 1).normalized()).toRotationMatrix();
    const Eigen::Vector3d cb = centre(), cm = centre();
    std::vector<Obstacle> scene = {{"s", SphereObstacle{centre(), 30 + 20 * u(rng)}},
                                   {"b", box_between(cb - Eigen::Vector3d(40, 40, 40), cb + Eigen::Vector3d(40, 40, 40))},
                                   {"c", CylinderObstacle{T, 30, 200}},
                                   {"m", box_as_mesh(box_between(cm - Eigen::Vector3d(50, 30, 40), cm + Eigen::Vector3d(50, 30, 40)))}};
    checkers.push_back(std::make_unique<CollisionChecker>(model, scene, o));
  }
  std::vector<Eigen::VectorXd> qs;
  for (int k = 0; k < 512; ++k) qs.push_back(random_q(model->robot(), rng));
  CheckerWorkspace ws(*checkers[0]);
  size_t k = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(checkers[(k / 64) % checkers.size()]->live_distance(as_span(qs[k % qs.size()]), ws));
    ++k;
  }
  state.counters["queries_per_s"] = benchmark::Counter(static_cast<double>(k), benchmark::Counter::kIsRate);
}

// --- planning over random scenes ---------------------------------------------------------------

struct Arm {
  std::string name;
  std::shared_ptr<const CollisionModel> model;
  int scenes;
};

const Arm& arm(const std::string& name) {
  static std::vector<Arm> arms;
  for (const Arm& a : arms)
    if (a.name == name) return a;
  if (name == "thesis-5dof") arms.push_back({name, CollisionModel::build(thesis_5dof_model()), 100});
  else if (name == "so101") {
    CollisionModelOptions o;
    o.mesh_dir = builtin_models_dir() + "/so101";
    arms.push_back({name, CollisionModel::build(load_urdf_model(builtin_model_urdf_path("so101")), o), 30});
  } else {
    arms.push_back({name, CollisionModel::build(load_urdf_model(std::string(TELEARM_TEST_DATA_DIR) + "/ur5.urdf")), 30});
  }
  return arms.back();
}

void BM_plan(benchmark::State& state, const std::string& name) {
  const Arm& a = arm(name);
  const RobotModel& robot = a.model->robot();
  const double reach = reach_mm(robot);
  std::vector<double> ms, solve_ms;
  int ok = 0, scenes = 0;
  for (auto _ : state) {
    std::mt19937_64 rng(191);
    Planner empty(std::make_shared<const CollisionChecker>(a.model, std::vector<Obstacle>{}));
    CheckerOptions margin;
    margin.padding_mm = 10;
    const CollisionChecker free_space(a.model, {}, margin);
    CheckerWorkspace ws(free_space);
    for (int s = 0; s < a.scenes; ++s) {
      Eigen::VectorXd start, goal;
      for (;;) {
        do start = random_q(robot, rng);
        while (!free_space.is_valid(as_span(start), ws));
        do goal = random_q(robot, rng);
        while (!free_space.is_valid(as_span(goal), ws));
        PlanRequest probe;
        probe.start = start;
        probe.goal_q = goal;
        probe.time_budget_s = 0.5;
        probe.simplify = false;
        if (empty.plan(probe).status == PlanStatus::ok) break;
      }
      const int n = 1 + static_cast<int>(rng() % 8);
      std::vector<Obstacle> scene;
      while (static_cast<int>(scene.size()) < n) {
        Obstacle o = random_obstacle(rng, reach, false, static_cast<int>(rng() % 2));
        const CollisionChecker alone(a.model, {o}, margin);
        CheckerWorkspace wa(alone);
        if (alone.is_valid(as_span(start), wa) && alone.is_valid(as_span(goal), wa)) scene.push_back(std::move(o));
      }
      Planner planner(std::make_shared<const CollisionChecker>(a.model, scene));
      PlanRequest request;
      request.start = start;
      request.goal_q = goal;
      request.time_budget_s = 1;
      request.seed = static_cast<std::uint32_t>(s + 1);
      const PlanResult r = planner.plan(request);
      ++scenes;
      if (r.status == PlanStatus::ok) {
        ++ok;
        ms.push_back(r.planning_time_s * 1e3);
        solve_ms.push_back(r.solve_time_s * 1e3);
      }
    }
  }
  std::sort(ms.begin(), ms.end());
  std::sort(solve_ms.begin(), solve_ms.end());
  auto pct = [](const std::vector<double>& v, double p) {
    return v.empty() ? 0.0 : v[std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size())))];
  };
  // p50_ms/p95_ms: the whole plan() call (planning, shortcutting, the 0.1 deg re-check);
  // solve_*: OMPL's solve alone.
  state.counters["p50_ms"] = pct(ms, 0.5);
  state.counters["p95_ms"] = pct(ms, 0.95);
  state.counters["solve_p50_ms"] = pct(solve_ms, 0.5);
  state.counters["solve_p95_ms"] = pct(solve_ms, 0.95);
  state.counters["success"] = scenes ? static_cast<double>(ok) / scenes : 0;
  state.counters["scenes"] = scenes;
}

BENCHMARK_CAPTURE(BM_check, ours, true)->Name("collision/check/ours")->ArgName("scene")->Arg(0)->Arg(1)->Arg(2);
BENCHMARK_CAPTURE(BM_check, fcl, false)->Name("collision/check/fcl")->ArgName("scene")->Arg(0)->Arg(1)->Arg(2);
BENCHMARK(BM_distance)->Name("collision/distance/fcl");
BENCHMARK_CAPTURE(BM_so101_distance, live, Query::live)->Name("collision/live/so101")->ArgName("table")->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_so101_distance, live_fcl, Query::live_fcl)->Name("collision/live_fcl/so101")->ArgName("table")->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_thesis_live, live, true)->Name("collision/live/thesis")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_thesis_live, live_fcl, false)->Name("collision/live_fcl/thesis")->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_so101_distance, exact, Query::exact)->Name("collision/exact/so101")->ArgName("table")->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_plan, thesis, std::string("thesis-5dof"))->Name("planning/thesis-5dof")->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_plan, so101, std::string("so101"))->Name("planning/so101")->Iterations(1)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_plan, ur5, std::string("ur5"))->Name("planning/ur5")->Iterations(1)->Unit(benchmark::kMillisecond);

}  // namespace
