// Kinematics benchmarks: telearm against Orocos KDL on the identical thesis chain, and the
// success table over 10k random reachable poses (printed to stderr so that
// --benchmark_format=json output on stdout stays valid JSON).
#include "kdl_chain.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/ik_analytic.hpp"
#include "telearm/kinematics/jacobian.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/kinematics/thesis_closed_form.hpp"
#include "telearm/model/builtin_models.hpp"

#include <benchmark/benchmark.h>
#include <fmt/format.h>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainiksolverpos_lma.hpp>
#include <kdl/chainjnttojacsolver.hpp>

#include <array>
#include <chrono>
#include <random>
#include <vector>

namespace {

using namespace telearm;

const RobotModel& model6() {
  static const RobotModel m = thesis_6dof_model();
  return m;
}

// 1024 seeded random configurations within the limits, cycled so nothing is constant-folded.
const std::vector<std::array<double, 6>>& configs() {
  static const std::vector<std::array<double, 6>> qs = [] {
    std::mt19937_64 rng(20141114);
    std::uniform_real_distribution<double> u(-M_PI, M_PI);
    std::vector<std::array<double, 6>> v(1024);
    for (auto& q : v)
      for (double& x : q) x = u(rng);
    return v;
  }();
  return qs;
}

const std::vector<Eigen::Isometry3d>& targets() {
  static const std::vector<Eigen::Isometry3d> ts = [] {
    std::vector<Eigen::Isometry3d> v;
    for (const auto& q : configs()) v.push_back(tool_pose(model6(), q));
    return v;
  }();
  return ts;
}

void BM_fk_telearm(benchmark::State& state) {
  const RobotModel& m = model6();
  size_t i = 0;
  for (auto _ : state) {
    Eigen::Isometry3d T = tool_pose(m, configs()[i++ & 1023]);
    benchmark::DoNotOptimize(T);
  }
}
BENCHMARK(BM_fk_telearm)->Name("fk/telearm");

void BM_fk_telearm_all_frames(benchmark::State& state) {
  const RobotModel& m = model6();
  FkWorkspace ws(m);
  size_t i = 0;
  for (auto _ : state) {
    forward_kinematics(m, configs()[i++ & 1023], ws);
    benchmark::DoNotOptimize(ws.T_base_tool);
  }
}
BENCHMARK(BM_fk_telearm_all_frames)->Name("fk_all_frames/telearm");

void BM_fk_thesis_closed_form(benchmark::State& state) {
  const ThesisLinkLengths L{ThesisArmDimensions::a2_mm, ThesisArmDimensions::a3_mm, ThesisArmDimensions::d6_mm};
  size_t i = 0;
  for (auto _ : state) {
    Eigen::Isometry3d T = thesis_fk_closed_form(L, configs()[i++ & 1023]);
    benchmark::DoNotOptimize(T);
  }
}
BENCHMARK(BM_fk_thesis_closed_form)->Name("fk/thesis_closed_form");

void BM_fk_kdl(benchmark::State& state) {
  const KDL::Chain chain = testing::kdl_chain_of(model6());
  KDL::ChainFkSolverPos_recursive fk(chain);
  std::vector<KDL::JntArray> qs;
  for (const auto& q : configs()) {
    KDL::JntArray j(6);
    for (unsigned k = 0; k < 6; ++k) j(k) = q[k];
    qs.push_back(j);
  }
  KDL::Frame F;
  size_t i = 0;
  for (auto _ : state) {
    fk.JntToCart(qs[i++ & 1023], F);
    benchmark::DoNotOptimize(F);
  }
}
BENCHMARK(BM_fk_kdl)->Name("fk/kdl");

void BM_jacobian_telearm(benchmark::State& state) {
  const RobotModel& m = model6();
  FkWorkspace ws(m);
  Jacobian J(6, m.dof());
  size_t i = 0;
  for (auto _ : state) {
    forward_kinematics(m, configs()[i++ & 1023], ws);
    geometric_jacobian(m, ws, J);
    benchmark::DoNotOptimize(J.data());
  }
}
BENCHMARK(BM_jacobian_telearm)->Name("jacobian/telearm");

void BM_jacobian_kdl(benchmark::State& state) {
  const KDL::Chain chain = testing::kdl_chain_of(model6());
  KDL::ChainJntToJacSolver jac(chain);
  std::vector<KDL::JntArray> qs;
  for (const auto& q : configs()) {
    KDL::JntArray j(6);
    for (unsigned k = 0; k < 6; ++k) j(k) = q[k];
    qs.push_back(j);
  }
  KDL::Jacobian J(6);
  size_t i = 0;
  for (auto _ : state) {
    jac.JntToJac(qs[i++ & 1023], J);
    benchmark::DoNotOptimize(J.data.data());
  }
}
BENCHMARK(BM_jacobian_kdl)->Name("jacobian/kdl");

void BM_ik_analytic_telearm(benchmark::State& state) {
  const AnalyticIk ik(model6());
  IkResult r;
  const std::array<double, 6> seed{};
  size_t i = 0;
  for (auto _ : state) {
    ik.solve(targets()[i++ & 1023], seed, r);
    benchmark::DoNotOptimize(r.q.data());
  }
}
BENCHMARK(BM_ik_analytic_telearm)->Name("ik_analytic/telearm");

KDL::Frame to_kdl(const Eigen::Isometry3d& T, double scale) {
  KDL::Frame F;
  for (int r = 0; r < 3; ++r) {
    F.p(r) = T.translation()[r] * scale;
    for (int c = 0; c < 3; ++c) F.M(r, c) = T.linear()(r, c);
  }
  return F;
}

void BM_ik_kdl_lma(benchmark::State& state) {
  // KDL's tolerances assume metres: give it the chain in metres.
  const KDL::Chain chain = testing::kdl_chain_of(model6(), 1e-3);
  KDL::ChainIkSolverPos_LMA ik(chain);
  KDL::JntArray seed(6), out(6);
  std::vector<KDL::Frame> fs;
  for (const auto& T : targets()) fs.push_back(to_kdl(T, 1e-3));
  size_t i = 0;
  for (auto _ : state) {
    int rc = ik.CartToJnt(seed, fs[i++ & 1023], out);
    benchmark::DoNotOptimize(rc);
  }
}
BENCHMARK(BM_ik_kdl_lma)->Name("ik/kdl_lma");

// Success over the same 10k random reachable poses (FK of seeded random configurations),
// counted at three accuracies: the pose reproduced by FK of the answer within 1e-9 mm and 1e-9
// rad (what our tests demand), 1e-3 mm and 1e-6 rad, and 0.1 mm and 1e-3 rad. For telearm
// every valid branch must meet it; KDL's LMA runs with its defaults from a zero seed (the
// chain in metres, as its tolerances assume).
void print_success_table() {
  const RobotModel& m = model6();
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-M_PI, M_PI);
  constexpr int n = 10000;
  std::vector<Eigen::Isometry3d> poses;
  for (int k = 0; k < n; ++k) {
    std::array<double, 6> q;
    for (double& x : q) x = u(rng);
    poses.push_back(tool_pose(m, q));
  }
  struct Tally {
    int tight = 0, mid = 0, loose = 0;
    void add(double dp_mm, double dr_rad) {
      tight += dp_mm <= 1e-9 && dr_rad <= 1e-9;
      mid += dp_mm <= 1e-3 && dr_rad <= 1e-6;
      loose += dp_mm <= 0.1 && dr_rad <= 1e-3;
    }
  };
  const AnalyticIk ik(m);
  IkResult r;
  const std::array<double, 6> zero{};
  auto t0 = std::chrono::steady_clock::now();
  for (const auto& T : poses) ik.solve(T, zero, r);
  const double us_ours = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() / n;
  Tally ours;
  for (const auto& T : poses) {
    ik.solve(T, zero, r);
    double worst_p = r.reachability == Reachability::exact && r.valid_count() > 0 ? 0 : INFINITY, worst_r = worst_p;
    for (int s = 0; s < r.branch_count; ++s) {
      if (r.status[static_cast<size_t>(s)] != BranchStatus::valid) continue;
      const Eigen::Isometry3d F = tool_pose(m, std::span<const double>(r.q[static_cast<size_t>(s)].data(), 6));
      worst_p = std::max(worst_p, (F.translation() - T.translation()).norm());
      worst_r = std::max(worst_r, rotation_distance_rad(F.linear(), T.linear()));
    }
    ours.add(worst_p, worst_r);
  }

  const KDL::Chain chain = testing::kdl_chain_of(m, 1e-3);
  KDL::ChainIkSolverPos_LMA lma(chain);
  KDL::ChainFkSolverPos_recursive kfk(chain);
  KDL::JntArray seed(6), out(6);
  t0 = std::chrono::steady_clock::now();
  std::vector<int> rcs;
  std::vector<KDL::JntArray> outs;
  for (const auto& T : poses) {
    rcs.push_back(lma.CartToJnt(seed, to_kdl(T, 1e-3), out));
    outs.push_back(out);
  }
  const double us_kdl = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() / n;
  Tally kdl;
  for (int k = 0; k < n; ++k) {
    if (rcs[static_cast<size_t>(k)] < 0) continue;
    KDL::Frame F;
    kfk.JntToCart(outs[static_cast<size_t>(k)], F);
    const KDL::Frame target = to_kdl(poses[static_cast<size_t>(k)], 1e-3);
    kdl.add((F.p - target.p).Norm() * 1e3, KDL::diff(F.M, target.M).Norm());
  }
  auto pct = [&](int c) { return 100.0 * c / n; };
  fmt::print(stderr, "\nIK success over {} random reachable poses (thesis-6dof, seeded)\n", n);
  fmt::print(stderr, "| solver | 1e-9 mm, 1e-9 rad | 1e-3 mm, 1e-6 rad | 0.1 mm, 1e-3 rad | mean time per pose |\n|---|---|---|---|---|\n");
  fmt::print(stderr, "| telearm analytic (all branches) | {:.2f} % | {:.2f} % | {:.2f} % | {:.3f} us |\n", pct(ours.tight), pct(ours.mid), pct(ours.loose), us_ours);
  fmt::print(stderr, "| KDL ChainIkSolverPos_LMA (zero seed, defaults) | {:.2f} % | {:.2f} % | {:.2f} % | {:.3f} us |\n", pct(kdl.tight), pct(kdl.mid), pct(kdl.loose), us_kdl);
}

}  // namespace

namespace telearm::bench {
void print_ik_numeric_table();  // bench_ik_numeric.cpp
}

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  print_success_table();
  telearm::bench::print_ik_numeric_table();
  return 0;
}
