// Levenberg-Marquardt IK with restarts. Errors are weighted into one 6-vector
//   e = [ (p_target - p) / L ; w * r ]
// where r is the rotation vector taking the current orientation to the target (full pose), the
// rotation taking the current approach axis onto the target's (position + approach; the roll
// component of the Jacobian is projected out), or zero (position only). Each iteration solves
// (J^T J + lambda I) dq = J^T e on fixed-size matrices, clamps q into the limits and keeps the
// step only if the error fell (lambda shrinks on success, grows on failure); a stalled attempt
// ends and a random restart follows. Everything lives on the stack or in the workspace.
#include "telearm/kinematics/ik_numeric.hpp"

#include "telearm/kinematics/rotation.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <random>
#include <stdexcept>

namespace telearm {

const char* to_string(IkMode m) noexcept {
  switch (m) {
    case IkMode::full_pose: return "full_pose";
    case IkMode::position_only: return "position_only";
    case IkMode::position_approach: return "position_approach";
  }
  return "?";
}

std::optional<IkMode> ik_mode_from_string(std::string_view s) noexcept {
  if (s == "full_pose" || s == "full") return IkMode::full_pose;
  if (s == "position_only" || s == "position") return IkMode::position_only;
  if (s == "position_approach" || s == "approach") return IkMode::position_approach;
  return std::nullopt;
}

namespace {

// Fixed sizes per joint count: the compiler then unrolls the small products and the Cholesky
// factorisation (the dynamic-size paths were 5x slower at these sizes).
template <int N>
using JMat = Eigen::Matrix<double, 6, N>;
template <int N>
using NMat = Eigen::Matrix<double, N, N>;
template <int N>
using NVec = Eigen::Matrix<double, N, 1>;
using Vec6 = Eigen::Matrix<double, 6, 1>;

// Sum of the fixed translations along the chain: a length the arm's reach is made of.
double chain_length_mm(const RobotModel& m) {
  double L = m.T_flange_tool().translation().norm();
  for (const Joint& j : m.joints()) {
    L += j.T_before.translation().norm() + j.T_after.translation().norm();
    if (j.type == JointType::prismatic) L += std::max(std::abs(j.min), std::abs(j.max));
  }
  return L > 1e-9 ? L : 1.0;
}

struct Evaluation {
  Vec6 e;                    // weighted error
  double cost = 0;           // |e|^2
  double position_mm = 0;    // unweighted residuals
  double rotation_rad = 0;
  Eigen::Vector3d a_current = Eigen::Vector3d::UnitZ();  // position_approach: current axis
};

// Rotation vector of R (axis * angle), stable near 0 and pi.
Eigen::Vector3d rotation_vector(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.axis() * aa.angle();
}

// LM schedule, tuned on the test arms (iterations per solve over 5000 random poses): start
// lightly damped, halve lambda after a good step, multiply it by 8 after a bad one, give up an
// attempt when lambda passes 1e4 or eight accepted steps in a row each gained less than 10 %.
constexpr double kMaxStepRad = 0.7, kLambda0 = 1e-2, kLambdaDown = 0.5, kLambdaUp = 8, kLambdaMax = 1e4;
constexpr double kSlowRatio = 0.9;
constexpr int kSlowSteps = 8;

// Solves A x = b for a symmetric positive definite A (J^T J + lambda I with lambda > 0) by an
// in-place Cholesky factorisation. Written out because Eigen's fixed-size LLT costs GCC about 4 s
// of template instantiation per joint count (half this file's build time) for the same arithmetic.
template <int N>
NVec<N> spd_solve(NMat<N> A, NVec<N> x) {
  for (int j = 0; j < N; ++j) {
    double d = A(j, j);
    for (int k = 0; k < j; ++k) d -= A(j, k) * A(j, k);
    d = std::sqrt(std::max(d, 1e-300));
    A(j, j) = d;
    for (int i = j + 1; i < N; ++i) {
      double s = A(i, j);
      for (int k = 0; k < j; ++k) s -= A(i, k) * A(j, k);
      A(i, j) = s / d;
    }
  }
  for (int i = 0; i < N; ++i) {  // L y = b
    for (int k = 0; k < i; ++k) x[i] -= A(i, k) * x[k];
    x[i] /= A(i, i);
  }
  for (int i = N - 1; i >= 0; --i) {  // L^T x = y
    for (int k = i + 1; k < N; ++k) x[i] -= A(k, i) * x[k];
    x[i] /= A(i, i);
  }
  return x;
}

template <int N>
class Solver {
 public:
  Solver(const RobotModel& m, const NumericIkOptions& o, double L, const Eigen::Isometry3d& T_target,
         NumericIkWorkspace& ws)
      : m_(m), o_(o), inv_L_(1.0 / L), T_(T_target), ws_(ws) {
    a_target_ = T_.linear() * o_.approach_axis_tool;
    for (int i = 0; i < N; ++i) {
      const Joint& j = m.actuated_joint(i);
      wraps_[static_cast<size_t>(i)] = j.type == JointType::revolute && j.max - j.min >= 2 * M_PI - 1e-9;
    }
  }

  void evaluate(const NVec<N>& q, Evaluation& ev) {
    forward_kinematics(m_, std::span<const double>(q.data(), static_cast<size_t>(N)), ws_.fk);
    const Eigen::Isometry3d& X = ws_.fk.T_base_tool;
    const Eigen::Vector3d dp = T_.translation() - X.translation();
    ev.position_mm = dp.norm();
    ev.e.head<3>() = dp * inv_L_;
    Eigen::Vector3d r = Eigen::Vector3d::Zero();
    switch (o_.mode) {
      case IkMode::full_pose:
        r = rotation_vector(T_.linear() * X.linear().transpose());
        ev.rotation_rad = r.norm();
        break;
      case IkMode::position_only:
        ev.rotation_rad = 0;
        break;
      case IkMode::position_approach: {
        const Eigen::Vector3d a = X.linear() * o_.approach_axis_tool;
        ev.a_current = a;
        const Eigen::Vector3d c = a.cross(a_target_);
        const double s = c.norm(), cosang = std::clamp(a.dot(a_target_), -1.0, 1.0);
        const double angle = std::atan2(s, cosang);
        if (s > 1e-12) {
          r = c * (angle / s);
        } else if (cosang < 0) {  // opposite: any axis perpendicular to a
          const Eigen::Vector3d perp = a.unitOrthogonal();
          r = perp * M_PI;
        }
        ev.rotation_rad = angle;
        break;
      }
    }
    ev.e.tail<3>() = o_.orientation_weight * r;
    ev.cost = ev.e.squaredNorm();
  }

  // Weighted Jacobian at the frames currently in the workspace.
  void jacobian(const Evaluation& ev, JMat<N>& J) {
    const Eigen::Vector3d p_tool = ws_.fk.T_base_tool.translation();
    const auto& joints = m_.joints();
    Eigen::Index col = 0;
    for (size_t i = 0; i < joints.size(); ++i) {
      const Joint& j = joints[i];
      if (j.type == JointType::fixed) continue;
      const Eigen::Vector3d z = ws_.fk.T_base_motion[i].linear().col(2);
      if (j.type == JointType::revolute) {
        J.template block<3, 1>(0, col) = z.cross(p_tool - ws_.fk.T_base_motion[i].translation()) * inv_L_;
        J.template block<3, 1>(3, col) = z;
      } else {
        J.template block<3, 1>(0, col) = z * inv_L_;
        J.template block<3, 1>(3, col).setZero();
      }
      ++col;
    }
    switch (o_.mode) {
      case IkMode::full_pose:
        J.template bottomRows<3>() *= o_.orientation_weight;
        break;
      case IkMode::position_only:
        J.template bottomRows<3>().setZero();
        break;
      case IkMode::position_approach: {
        // Rotation about the approach axis does not change it: project that component out.
        const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - ev.a_current * ev.a_current.transpose();
        J.template bottomRows<3>() = o_.orientation_weight * (P * J.template bottomRows<3>());
        break;
      }
    }
  }

  bool converged(const Evaluation& ev) const {
    return ev.position_mm <= o_.position_tolerance_mm && ev.rotation_rad <= o_.orientation_tolerance_rad;
  }

  // Into the limits. A revolute joint whose range covers the whole circle wraps around
  // instead of stopping, so a solution across the +-pi seam stays reachable by descent.
  void clamp(NVec<N>& q) const {
    for (int i = 0; i < N; ++i) {
      const Joint& j = m_.actuated_joint(i);
      if (wraps_[static_cast<size_t>(i)]) {
        if (q[i] > j.max) q[i] -= 2 * M_PI;
        if (q[i] < j.min) q[i] += 2 * M_PI;
      }
      q[i] = std::clamp(q[i], j.min, j.max);
    }
  }

  // One LM descent from q (in place). Returns true on convergence; ev holds q's evaluation.
  bool descend(NVec<N>& q, Evaluation& ev, int& iterations) {
    clamp(q);
    evaluate(q, ev);
    if (converged(ev)) return true;
    JMat<N> J;
    jacobian(ev, J);
    double lambda = kLambda0;
    int slow = 0;
    NVec<N> q_new;
    Evaluation ev_new;
    for (int it = 0; it < o_.max_iterations; ++it) {
      ++iterations;
      // Joints resting on a limit whose step would push them further out are held for this
      // step (an active set), so the others move in a direction that still reduces the error;
      // clamping the whole step instead stalls the descent along a limit.
      NVec<N> dq;
      JMat<N> Jm = J;
      for (int pass = 0; pass < 2; ++pass) {
        NMat<N> A = Jm.transpose().lazyProduct(Jm);
        A.diagonal().array() += lambda;
        dq = spd_solve<N>(A, Jm.transpose().lazyProduct(ev.e));
        bool held = false;
        for (int i = 0; i < N; ++i) {
          const Joint& j = m_.actuated_joint(i);
          if (wraps_[static_cast<size_t>(i)] || Jm.col(i).isZero(0.0)) continue;
          if ((q[i] <= j.min && dq[i] < 0) || (q[i] >= j.max && dq[i] > 0)) {
            Jm.col(i).setZero();
            held = true;
          }
        }
        if (!held) break;
      }
      // A bounded step keeps the linearisation meaningful far from the target.
      const double step = dq.cwiseAbs().maxCoeff();
      if (step > kMaxStepRad) dq *= kMaxStepRad / step;
      q_new = q + dq;
      clamp(q_new);
      evaluate(q_new, ev_new);
      if (ev_new.cost < ev.cost) {
        slow = ev_new.cost > kSlowRatio * ev.cost ? slow + 1 : 0;
        q = q_new;
        ev = ev_new;
        if (converged(ev)) return true;
        jacobian(ev, J);
        lambda = std::max(lambda * kLambdaDown, 1e-9);
        if (slow >= kSlowSteps) return false;  // crawling: a restart is cheaper
      } else {
        lambda *= kLambdaUp;
        if (lambda > kLambdaMax) return false;  // no descent direction left (a limit or a local minimum)
        // The workspace now holds the rejected q_new's frames; J still belongs to q.
      }
    }
    return false;
  }

 private:
  const RobotModel& m_;
  const NumericIkOptions& o_;
  double inv_L_;
  const Eigen::Isometry3d& T_;
  NumericIkWorkspace& ws_;
  Eigen::Vector3d a_target_;
  std::array<bool, N> wraps_{};
};

// Moves each revolute value by whole turns toward the seed while staying inside the limits.
template <int N>
void unwrap_toward(const RobotModel& m, std::span<const double> seed, NVec<N>& q) {
  for (int i = 0; i < m.dof(); ++i) {
    const Joint& j = m.actuated_joint(i);
    if (j.type != JointType::revolute) continue;
    const double turns = std::round((q[i] - seed[static_cast<size_t>(i)]) / (2 * M_PI));
    for (double k : {turns, turns - 1, turns + 1}) {
      const double v = q[i] - k * 2 * M_PI;
      if (k != 0 && v >= j.min && v <= j.max && std::abs(v - seed[static_cast<size_t>(i)]) < std::abs(q[i] - seed[static_cast<size_t>(i)])) {
        q[i] = v;
        break;
      }
    }
  }
}

template <int N>
double distance2(std::span<const double> seed, const NVec<N>& q) {
  double d = 0;
  for (Eigen::Index i = 0; i < q.size(); ++i) d += (q[i] - seed[static_cast<size_t>(i)]) * (q[i] - seed[static_cast<size_t>(i)]);
  return d;
}

// Uniform in [0, 1) from 53 random bits: the same sequence with every standard library.
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

}  // namespace

NumericIk::NumericIk(const RobotModel& model, NumericIkOptions options) : model_(&model), options_(options) {
  if (model.dof() < 1 || model.dof() > kMaxDof)
    throw std::invalid_argument(fmt::format("numeric IK: model '{}' has {} joints, expected 1..{}", model.name(), model.dof(), kMaxDof));
  auto positive = [](double v, const char* name) {
    if (!(v > 0) || !std::isfinite(v))
      throw std::invalid_argument(fmt::format("numeric IK option '{}' must be a finite number > 0, got {}", name, v));
  };
  positive(options_.position_tolerance_mm, "position_tolerance_mm");
  positive(options_.orientation_tolerance_rad, "orientation_tolerance_rad");
  positive(options_.orientation_weight, "orientation_weight");
  if (!(options_.length_scale_mm >= 0) || !std::isfinite(options_.length_scale_mm))
    throw std::invalid_argument(fmt::format("numeric IK option 'length_scale_mm' must be >= 0 (0 = the chain's reach), got {}", options_.length_scale_mm));
  if (!std::isfinite(options_.time_budget_us))
    throw std::invalid_argument("numeric IK option 'time_budget_us' must be finite (<= 0 for no time limit)");
  if (options_.max_attempts < 1) throw std::invalid_argument(fmt::format("numeric IK option 'max_attempts' must be >= 1, got {}", options_.max_attempts));
  if (options_.max_iterations < 1) throw std::invalid_argument(fmt::format("numeric IK option 'max_iterations' must be >= 1, got {}", options_.max_iterations));
  if (options_.max_solutions < 1 || options_.max_solutions > kMaxIkBranches)
    throw std::invalid_argument(fmt::format("numeric IK option 'max_solutions' must be in 1..{}, got {}", kMaxIkBranches, options_.max_solutions));
  if (!(options_.approach_axis_tool.norm() > 1e-9) || !options_.approach_axis_tool.allFinite())
    throw std::invalid_argument("numeric IK option 'approach_axis_tool' must be a finite non-zero vector");
  options_.approach_axis_tool.normalize();
  length_scale_mm_ = options_.length_scale_mm > 0 ? options_.length_scale_mm : chain_length_mm(model);
}

namespace {

template <int N>
void solve_n(const RobotModel& m, const NumericIkOptions& o, double length_scale_mm,
             const Eigen::Isometry3d& T_base_tool_target, std::span<const double> seed, NumericIkWorkspace& ws,
             IkResult& out, NumericIkStats* stats) noexcept {
  const auto t0 = std::chrono::steady_clock::now();
  constexpr int n = N;
  Solver<N> solver(m, o, length_scale_mm, T_base_tool_target, ws);
  NumericIkStats st;
  out = IkResult{};
  out.dof = n;

  int found = 0;
  NVec<N> best_q = NVec<N>::Zero(), q;
  double best_cost = std::numeric_limits<double>::infinity();
  Evaluation ev, best_ev;
  std::mt19937_64 rng;  // seeded only when a restart is needed (seeding costs ~1 us)
  bool rng_ready = false;
  for (int attempt = 0; attempt < o.max_attempts; ++attempt) {
    if (attempt == 0) {
      for (int i = 0; i < n; ++i) q[i] = seed[static_cast<size_t>(i)];
    } else {
      if (!rng_ready) {
        rng.seed(o.rng_seed);
        rng_ready = true;
      }
      for (int i = 0; i < n; ++i) {
        const Joint& j = m.actuated_joint(i);
        // Wide (continuous) ranges: draw one turn around zero; the unwrap below adjusts.
        const double lo = std::max(j.min, -M_PI), hi = std::min(j.max, M_PI);
        q[i] = lo < hi ? lo + (hi - lo) * uniform01(rng) : j.min + (j.max - j.min) * uniform01(rng);
      }
    }
    ++st.attempts;
    const bool ok = solver.descend(q, ev, st.iterations);
    if (ok) {
      unwrap_toward(m, seed, q);
      bool duplicate = false;
      for (int s = 0; s < found && !duplicate; ++s) {
        double diff = 0;
        for (int i = 0; i < n; ++i) diff = std::max(diff, std::abs(out.q[static_cast<size_t>(s)][static_cast<size_t>(i)] - q[i]));
        duplicate = diff < 1e-6;
      }
      if (!duplicate) {
        for (int i = 0; i < n; ++i) out.q[static_cast<size_t>(found)][static_cast<size_t>(i)] = q[i];
        out.status[static_cast<size_t>(found)] = BranchStatus::valid;
        ++found;
      }
      if (found >= o.max_solutions) break;
    } else if (found == 0 && ev.cost < best_cost) {
      best_cost = ev.cost;
      best_q = q;
    }
    if (o.time_budget_us > 0 &&
        std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() >= o.time_budget_us) {
      st.budget_exhausted = attempt + 1 < o.max_attempts;
      break;
    }
  }

  if (found > 0) {
    double dmin = std::numeric_limits<double>::infinity();
    for (int s = 0; s < found; ++s) {
      for (int i = 0; i < n; ++i) q[i] = out.q[static_cast<size_t>(s)][static_cast<size_t>(i)];
      const double d = distance2(seed, q);
      if (d < dmin) {
        dmin = d;
        out.nearest = s;
        best_q = q;
      }
    }
    out.branch_count = found;
    out.reachability = Reachability::exact;
  } else {
    for (int i = 0; i < n; ++i) out.q[0][static_cast<size_t>(i)] = best_q[i];
    out.status[0] = BranchStatus::unreachable;
    out.branch_count = 1;
    out.nearest = -1;
    out.reachability = Reachability::unreachable;
  }
  solver.evaluate(best_q, best_ev);
  out.T_base_tool_solved = ws.fk.T_base_tool;
  out.position_residual_mm = best_ev.position_mm;
  out.orientation_residual_rad = best_ev.rotation_rad;
  st.elapsed_us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
  if (stats) *stats = st;
}

}  // namespace

void NumericIk::solve(const Eigen::Isometry3d& T_base_tool_target, std::span<const double> seed, NumericIkWorkspace& ws,
                      IkResult& out, NumericIkStats* stats) const noexcept {
  const RobotModel& m = *model_;
  switch (m.dof()) {
#define TELEARM_SOLVE_N(n) \
  case n: return solve_n<n>(m, options_, length_scale_mm_, T_base_tool_target, seed, ws, out, stats);
    TELEARM_SOLVE_N(1) TELEARM_SOLVE_N(2) TELEARM_SOLVE_N(3) TELEARM_SOLVE_N(4)
    TELEARM_SOLVE_N(5) TELEARM_SOLVE_N(6) TELEARM_SOLVE_N(7) TELEARM_SOLVE_N(8)
#undef TELEARM_SOLVE_N
    default: break;  // the constructor accepts 1..kMaxDof joints only
  }
}

}  // namespace telearm
