// Numeric IK benchmarks: telearm's LM-with-restarts against Orocos KDL's ChainIkSolverPos_LMA
// and ChainIkSolverPos_NR_JL on the identical chains (the URDF test arms), and the success/time
// table over 10k seeded random reachable poses per arm (stderr; called from main()).
#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/ik_solver.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/urdf_import.hpp"

#include <benchmark/benchmark.h>
#include <fmt/format.h>
#include <kdl/chain.hpp>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainiksolverpos_lma.hpp>
#include <kdl/chainiksolverpos_nr_jl.hpp>
#include <kdl/chainiksolvervel_pinv.hpp>

#include <ctime>
#include <algorithm>
#include <chrono>
#include <memory>
#include <random>
#include <string>
#include <vector>

namespace telearm::bench {
namespace {

struct Arm {
  std::string name;
  std::string file;
  IkMode mode;
};

const std::vector<Arm>& arms() {
  static const std::vector<Arm> a = {{"ur5", "ur5.urdf", IkMode::full_pose},
                                     {"panda", "panda.urdf", IkMode::full_pose},
                                     {"thesis_6dof", "thesis_6dof.urdf", IkMode::full_pose},
                                     {"so101_class", "so101_class.urdf", IkMode::position_approach}};
  return a;
}

const RobotModel& model_of(const Arm& arm) {
  static std::vector<std::unique_ptr<RobotModel>> cache(arms().size());
  const size_t i = static_cast<size_t>(&arm - arms().data());
  if (!cache[i]) cache[i] = std::make_unique<RobotModel>(load_urdf_model(std::string(TELEARM_TEST_DATA_DIR) + "/" + arm.file));
  return *cache[i];
}

// The same chain for KDL, in metres (its default tolerances assume SI units): one fixed segment
// for T_before and one joint segment carrying T_after, per row of the uniform form.
KDL::Frame kdl_frame(const Eigen::Isometry3d& T, double scale) {
  KDL::Frame F;
  for (int r = 0; r < 3; ++r) {
    F.p(r) = T.translation()[r] * scale;
    for (int c = 0; c < 3; ++c) F.M(r, c) = T.linear()(r, c);
  }
  return F;
}

KDL::Chain kdl_chain_of(const RobotModel& m) {
  KDL::Chain chain;
  for (const Joint& j : m.joints()) {
    chain.addSegment(KDL::Segment(KDL::Joint(KDL::Joint::None), kdl_frame(j.T_before, 1e-3)));
    const KDL::Joint::JointType type = j.type == JointType::fixed ? KDL::Joint::None
                                       : j.type == JointType::prismatic ? KDL::Joint::TransZ : KDL::Joint::RotZ;
    const double offset = j.type == JointType::prismatic ? j.offset * 1e-3 : j.offset;
    chain.addSegment(KDL::Segment(KDL::Joint(type, 1.0, offset), kdl_frame(j.T_after, 1e-3)));
  }
  chain.addSegment(KDL::Segment(KDL::Joint(KDL::Joint::None), kdl_frame(m.T_flange_tool(), 1e-3)));
  return chain;
}

struct Problem {
  std::vector<Eigen::Isometry3d> targets;
  std::vector<KDL::Frame> kdl_targets;
};

Problem problem(const RobotModel& m, int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  Problem p;
  std::vector<double> q(static_cast<size_t>(m.dof()));
  for (int k = 0; k < n; ++k) {
    for (int i = 0; i < m.dof(); ++i)
      q[static_cast<size_t>(i)] = std::uniform_real_distribution<double>(m.actuated_joint(i).min, m.actuated_joint(i).max)(rng);
    p.targets.push_back(tool_pose(m, q));
    p.kdl_targets.push_back(kdl_frame(p.targets.back(), 1e-3));
  }
  return p;
}

KDL::JntArray kdl_home(const RobotModel& m) {
  KDL::JntArray q(static_cast<unsigned>(m.dof()));
  const Eigen::VectorXd h = m.home();
  for (int i = 0; i < m.dof(); ++i) q(static_cast<unsigned>(i)) = h[i];
  return q;
}

Eigen::Matrix<double, 6, 1> lma_weights(IkMode mode) {
  Eigen::Matrix<double, 6, 1> L;
  // KDL's LMA cannot express "approach axis only": the 5-DOF arm gets position only.
  if (mode == IkMode::full_pose) L << 1, 1, 1, 0.1, 0.1, 0.1;
  else L << 1, 1, 1, 0, 0, 0;
  return L;
}

void BM_telearm(benchmark::State& state, const Arm* arm) {
  const RobotModel& m = model_of(*arm);
  IkSolverOptions o;
  o.mode = arm->mode;
  IkSolver solver(m, o);
  const Problem p = problem(m, 1024, 11);
  const Eigen::VectorXd home = m.home();
  IkResult r;
  size_t i = 0;
  for (auto _ : state) {
    solver.solve(p.targets[i++ & 1023], as_span(home), r);
    benchmark::DoNotOptimize(r.q.data());
  }
}

void BM_kdl_lma(benchmark::State& state, const Arm* arm) {
  const RobotModel& m = model_of(*arm);
  const KDL::Chain chain = kdl_chain_of(m);  // KDL's solvers keep a reference to the chain
  KDL::ChainIkSolverPos_LMA ik(chain, lma_weights(arm->mode));
  const Problem p = problem(m, 1024, 11);
  const KDL::JntArray seed = kdl_home(m);
  KDL::JntArray out(seed.rows());
  size_t i = 0;
  for (auto _ : state) {
    int rc = ik.CartToJnt(seed, p.kdl_targets[i++ & 1023], out);
    benchmark::DoNotOptimize(rc);
  }
}

struct NrJl {
  explicit NrJl(const RobotModel& m)
      : chain(kdl_chain_of(m)), qmin(static_cast<unsigned>(m.dof())), qmax(static_cast<unsigned>(m.dof())), fk(chain), vel(chain) {
    for (int i = 0; i < m.dof(); ++i) {
      qmin(static_cast<unsigned>(i)) = m.actuated_joint(i).min;
      qmax(static_cast<unsigned>(i)) = m.actuated_joint(i).max;
    }
    ik = std::make_unique<KDL::ChainIkSolverPos_NR_JL>(chain, qmin, qmax, fk, vel, 100, 1e-6);
  }
  KDL::Chain chain;
  KDL::JntArray qmin, qmax;
  KDL::ChainFkSolverPos_recursive fk;
  KDL::ChainIkSolverVel_pinv vel;
  std::unique_ptr<KDL::ChainIkSolverPos_NR_JL> ik;
};

void BM_kdl_nr_jl(benchmark::State& state, const Arm* arm) {
  const RobotModel& m = model_of(*arm);
  NrJl s(m);
  const Problem p = problem(m, 1024, 11);
  const KDL::JntArray seed = kdl_home(m);
  KDL::JntArray out(seed.rows());
  size_t i = 0;
  for (auto _ : state) {
    int rc = s.ik->CartToJnt(seed, p.kdl_targets[i++ & 1023], out);
    benchmark::DoNotOptimize(rc);
  }
}

[[maybe_unused]] const bool registered = [] {
  for (const Arm& a : arms()) {
    benchmark::RegisterBenchmark(("ik_numeric/telearm_" + a.name).c_str(), BM_telearm, &a);
    benchmark::RegisterBenchmark(("ik_numeric/kdl_lma_" + a.name).c_str(), BM_kdl_lma, &a);
    if (a.mode == IkMode::full_pose) benchmark::RegisterBenchmark(("ik_numeric/kdl_nr_jl_" + a.name).c_str(), BM_kdl_nr_jl, &a);
  }
  return true;
}();

// Success as the solver's user sees it: the returned joints, put through telearm's FK, reach
// the target (what the mode constrains) within 1e-3 mm and 1e-5 rad, inside the limits.
bool reaches(const RobotModel& m, IkMode mode, const Eigen::Isometry3d& target, std::span<const double> q) {
  Eigen::VectorXd qv(static_cast<Eigen::Index>(q.size()));
  for (size_t i = 0; i < q.size(); ++i) qv[static_cast<Eigen::Index>(i)] = q[i];
  if (!m.within_limits(qv, 1e-9)) return false;
  const Eigen::Isometry3d T = tool_pose(m, q);
  if ((T.translation() - target.translation()).norm() > 1e-3) return false;
  if (mode == IkMode::full_pose) return rotation_distance_rad(T.linear(), target.linear()) <= 1e-5;
  if (mode == IkMode::position_approach) {
    const Eigen::Vector3d a = T.linear().col(2), at = target.linear().col(2);
    return std::atan2(a.cross(at).norm(), a.dot(at)) <= 1e-5;
  }
  return true;
}

struct Row {
  std::string solver;
  int ok = 0, n = 0;
  double mean_us = 0, p99_us = 0, max_us = 0, cpu_mean_us = 0;
};

// This thread's CPU time (us): on a shared, loaded machine wall-clock means include waiting.
double thread_cpu_us() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) * 1e6 + static_cast<double>(t.tv_nsec) * 1e-3;
}

Row summarise(std::string solver, int ok, std::vector<double>& times, double cpu_total_us) {
  Row r;
  r.cpu_mean_us = cpu_total_us / static_cast<double>(times.size());
  r.solver = std::move(solver);
  r.ok = ok;
  r.n = static_cast<int>(times.size());
  double sum = 0;
  for (double t : times) sum += t;
  r.mean_us = sum / r.n;
  std::sort(times.begin(), times.end());
  r.p99_us = times[static_cast<size_t>(0.99 * (r.n - 1))];
  r.max_us = times.back();
  return r;
}

using Clock = std::chrono::steady_clock;

}  // namespace

void print_ik_numeric_table() {
  constexpr int n = 10000;
  fmt::print(stderr, "\nNumeric IK over {} seeded random reachable poses per arm (seed = home; success = FK of the "
                     "answer within 1e-3 mm / 1e-5 rad, inside the limits)\n", n);
  fmt::print(stderr, "| arm | dof | mode | solver | success | mean (wall) | mean (CPU) | p99 (wall) | max (wall) |\n"
                     "|---|---|---|---|---|---|---|---|---|\n");
  for (const Arm& a : arms()) {
    const RobotModel& m = model_of(a);
    const Problem p = problem(m, n, 20261213);
    const Eigen::VectorXd home = m.home();
    std::vector<Row> rows;
    {
      IkSolverOptions o;
      o.mode = a.mode;  // default budget 5 ms, restarts, first solution
      IkSolver solver(m, o);
      IkResult r;
      std::vector<double> times;
      int ok = 0;
      double cpu = 0;
      for (const auto& T : p.targets) {
        const double c0 = thread_cpu_us();
        const auto t0 = Clock::now();
        solver.solve(T, as_span(home), r);
        times.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
        cpu += thread_cpu_us() - c0;
        ok += r.reachability == Reachability::exact &&
              reaches(m, a.mode, T, std::span<const double>(r.q[static_cast<size_t>(r.nearest)].data(), static_cast<size_t>(m.dof())));
      }
      rows.push_back(summarise("telearm LM + restarts (5 ms budget)", ok, times, cpu));
    }
    auto kdl_rows = [&](const char* label, auto&& solve) {
      std::vector<double> times;
      int ok = 0;
      KDL::JntArray out(static_cast<unsigned>(m.dof()));
      std::vector<double> q(static_cast<size_t>(m.dof()));
      double cpu = 0;
      for (size_t k = 0; k < p.targets.size(); ++k) {
        const double c0 = thread_cpu_us();
        const auto t0 = Clock::now();
        const int rc = solve(p.kdl_targets[k], out);
        times.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
        cpu += thread_cpu_us() - c0;
        for (int i = 0; i < m.dof(); ++i) q[static_cast<size_t>(i)] = out(static_cast<unsigned>(i));
        ok += rc >= 0 && reaches(m, a.mode == IkMode::full_pose ? IkMode::full_pose : IkMode::position_only, p.targets[k], q);
      }
      rows.push_back(summarise(label, ok, times, cpu));
    };
    const KDL::JntArray seed = kdl_home(m);
    const KDL::Chain chain = kdl_chain_of(m);
    KDL::ChainIkSolverPos_LMA lma(chain, lma_weights(a.mode));
    kdl_rows(a.mode == IkMode::full_pose ? "KDL ChainIkSolverPos_LMA" : "KDL ChainIkSolverPos_LMA (position only)",
             [&](const KDL::Frame& F, KDL::JntArray& out) { return lma.CartToJnt(seed, F, out); });
    if (a.mode == IkMode::full_pose) {
      NrJl s(m);
      kdl_rows("KDL ChainIkSolverPos_NR_JL", [&](const KDL::Frame& F, KDL::JntArray& out) { return s.ik->CartToJnt(seed, F, out); });
    }
    for (const Row& r : rows)
      fmt::print(stderr, "| {} | {} | {} | {} | {:.2f} % | {:.1f} us | {:.1f} us | {:.1f} us | {:.1f} us |\n", a.name, m.dof(),
                 to_string(a.mode), r.solver, 100.0 * r.ok / r.n, r.mean_us, r.cpu_mean_us, r.p99_us, r.max_us);
  }
}

}  // namespace telearm::bench
