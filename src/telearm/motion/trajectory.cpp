// Trajectory profiles (see trajectory.hpp). The formulas are the textbook ones; what is ours
// is that every limit is checked by the tests at every sample, not assumed.
#include "telearm/motion/trajectory.hpp"

#include "telearm/kinematics/rotation.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

namespace telearm::motion {
namespace {

void require_positive(double v, const char* what) {
  if (!(std::isfinite(v) && v > 0)) throw std::invalid_argument(fmt::format("{} must be a finite number > 0, got {}", what, v));
}

// Quintic rest-to-rest blend s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its derivatives.
void quintic(double tau, double& s, double& ds, double& dds) {
  const double t2 = tau * tau, t3 = t2 * tau;
  s = t3 * (10 - 15 * tau + 6 * t2);
  ds = 30 * t2 * (1 - 2 * tau + t2);
  dds = 60 * tau * (1 - 3 * tau + 2 * t2);
}

// Peak |ds/dtau| = 15/8 at tau = 1/2; peak |d2s/dtau2| = 10/sqrt(3) at tau = (3 -+ sqrt 3)/6.
constexpr double kQuinticPeakVel = 15.0 / 8.0;
const double kQuinticPeakAcc = 10.0 / std::sqrt(3.0);

}  // namespace

TrapezoidProfile::TrapezoidProfile(double distance, double v_max, double a_max) : distance_(distance) {
  if (!(std::isfinite(distance) && distance >= 0))
    throw std::invalid_argument(fmt::format("move distance must be a finite number >= 0, got {}", distance));
  require_positive(v_max, "velocity limit");
  require_positive(a_max, "acceleration limit");
  a_ = a_max;
  if (distance == 0) return;
  if (distance >= v_max * v_max / a_max) {  // reaches cruise speed
    v_ = v_max;
    t_acc_ = v_max / a_max;
    duration_ = distance / v_max + t_acc_;
  } else {  // triangle
    t_acc_ = std::sqrt(distance / a_max);
    v_ = a_max * t_acc_;
    duration_ = 2 * t_acc_;
  }
}

void TrapezoidProfile::stretch_to(double duration) {
  if (!(duration >= duration_)) throw std::invalid_argument(fmt::format("cannot shorten a move to {} s (it needs {} s)", duration, duration_));
  if (distance_ == 0 || duration == duration_) {
    duration_ = duration;
    return;
  }
  // Keep the acceleration phase's share of the time: t_acc = f T, v = d / (T (1 - f)),
  // a = v / t_acc. Both v and a shrink when T grows.
  const double f = t_acc_ / duration_;
  duration_ = duration;
  t_acc_ = f * duration;
  v_ = distance_ / (duration * (1 - f));
  a_ = v_ / t_acc_;
}

TrapezoidProfile TrapezoidProfile::with_shape(double distance, double duration, double f) {
  TrapezoidProfile p;
  p.distance_ = distance;
  p.duration_ = duration;
  if (distance == 0 || duration == 0) return p;
  p.t_acc_ = f * duration;
  p.v_ = distance / (duration * (1 - f));
  p.a_ = p.v_ / p.t_acc_;
  return p;
}

void TrapezoidProfile::sample(double t, double& s, double& v, double& a) const noexcept {
  if (distance_ == 0 || duration_ == 0) {
    s = v = a = 0;
    return;
  }
  t = std::clamp(t, 0.0, duration_);
  const double t_dec = duration_ - t_acc_;
  if (t < t_acc_) {
    s = 0.5 * a_ * t * t;
    v = a_ * t;
    a = a_;
  } else if (t <= t_dec) {
    s = 0.5 * a_ * t_acc_ * t_acc_ + v_ * (t - t_acc_);
    v = v_;
    a = 0;
  } else {
    const double r = duration_ - t;
    s = distance_ - 0.5 * a_ * r * r;
    v = a_ * r;
    a = -a_;
  }
  if (t >= duration_) s = distance_;  // land exactly
}

JointMove::JointMove(const Eigen::VectorXd& q0, const Eigen::VectorXd& q1, const Eigen::VectorXd& v_max,
                     const Eigen::VectorXd& a_max, Profile profile)
    : q0_(q0), profile_(profile) {
  const Eigen::Index n = q0.size();
  // Sizes first: q1 - q0 of different sizes would read past the shorter one.
  if (q1.size() != n || v_max.size() != n || a_max.size() != n)
    throw std::invalid_argument(fmt::format("joint move: expected q0, q1, v_max, a_max of one size, got {}, {}, {}, {}",
                                            n, q1.size(), v_max.size(), a_max.size()));
  delta_ = q1 - q0;
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!std::isfinite(q0[i]) || !std::isfinite(q1[i]))
      throw std::invalid_argument(fmt::format("joint move: joint {} start/end must be finite, got {} -> {}", i + 1, q0[i], q1[i]));
    require_positive(v_max[i], "joint velocity limit");
    require_positive(a_max[i], "joint acceleration limit");
  }
  // The slowest joint sets the duration; the path is s(t) in [0, 1] shared by all joints, so
  // joint i moves delta_i * s(t) and its speed is |delta_i| * s'(t).
  double T = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double d = std::abs(delta_[i]);
    if (d == 0) continue;
    if (profile == Profile::trapezoidal) {
      T = std::max(T, TrapezoidProfile(d, v_max[i], a_max[i]).duration());
    } else {
      T = std::max({T, kQuinticPeakVel * d / v_max[i], std::sqrt(kQuinticPeakAcc * d / a_max[i])});
    }
  }
  duration_ = T;
  if (profile == Profile::trapezoidal && T > 0) {
    // One normalised trapezoid s(t) in [0, 1] shared by all joints. With duration T and
    // acceleration share f, joint i needs |d_i| / (T (1 - f)) <= v_i and
    // |d_i| / (T^2 f (1 - f)) <= a_i. For a given T the best f is min(1/2, 1 - alpha) with
    // alpha = max |d_i| / (v_i T); feasibility grows with T, so bisect for the least feasible T,
    // starting from the slowest single joint's time (a lower bound).
    auto best_f = [&](double Tc, bool& feasible) {
      double alpha = 0, beta = 0;
      for (Eigen::Index i = 0; i < n; ++i) {
        const double d = std::abs(delta_[i]);
        alpha = std::max(alpha, d / (v_max[i] * Tc));
        beta = std::max(beta, d / (a_max[i] * Tc * Tc));
      }
      const double f = std::min(0.5, 1 - alpha);
      feasible = f > 0 && f * (1 - f) >= beta * (1 - 1e-12);
      return f;
    };
    bool ok = false;
    double lo = T, hi = T;
    best_f(hi, ok);
    while (!ok) {
      lo = hi;
      hi *= 1.25;
      best_f(hi, ok);
    }
    for (int it = 0; it < 60 && hi - lo > 1e-12 * hi; ++it) {
      const double mid = 0.5 * (lo + hi);
      bool mid_ok = false;
      best_f(mid, mid_ok);
      (mid_ok ? hi : lo) = mid;
    }
    duration_ = hi;
    const double f = best_f(hi, ok);
    shape_ = TrapezoidProfile::with_shape(1.0, hi, f);
  }
}

void JointMove::sample(double t, Eigen::VectorXd& q, Eigen::VectorXd& qd, Eigen::VectorXd& qdd) const noexcept {
  double s = 1, ds = 0, dds = 0;
  if (duration_ > 0) {
    if (profile_ == Profile::trapezoidal) {
      shape_.sample(t, s, ds, dds);
    } else {
      const double tau = std::clamp(t / duration_, 0.0, 1.0);
      quintic(tau, s, ds, dds);
      ds /= duration_;
      dds /= duration_ * duration_;
    }
  }
  q = q0_ + delta_ * s;
  qd = delta_ * ds;
  qdd = delta_ * dds;
}

TaskLine::TaskLine(const Eigen::Isometry3d& T_start, const Eigen::Isometry3d& T_end, double v_max_mm_s, double a_max_mm_s2,
                   double w_max_rad_s, double alpha_max_rad_s2)
    : p0_(T_start.translation()), p1_(T_end.translation()), q0_(T_start.linear()), q1_(T_end.linear()) {
  require_positive(v_max_mm_s, "linear speed limit");
  require_positive(a_max_mm_s2, "linear acceleration limit");
  require_positive(w_max_rad_s, "angular speed limit");
  require_positive(alpha_max_rad_s2, "angular acceleration limit");
  if (!p0_.allFinite() || !p1_.allFinite()) throw std::invalid_argument("task line: start and end positions must be finite");
  length_mm_ = (p1_ - p0_).norm();
  angle_rad_ = q0_.angularDistance(q1_);
  // Along u in [0, 1]: linear speed = L du/dt, angular speed = angle du/dt (SLERP is uniform).
  double v_u = INFINITY, a_u = INFINITY;
  if (length_mm_ > 0) {
    v_u = std::min(v_u, v_max_mm_s / length_mm_);
    a_u = std::min(a_u, a_max_mm_s2 / length_mm_);
  }
  if (angle_rad_ > 0) {
    v_u = std::min(v_u, w_max_rad_s / angle_rad_);
    a_u = std::min(a_u, alpha_max_rad_s2 / angle_rad_);
  }
  if (std::isfinite(v_u)) profile_ = TrapezoidProfile(1.0, v_u, a_u);
}

double TaskLine::progress(double t) const noexcept {
  double u = 1, du, ddu;
  if (profile_.duration() > 0) profile_.sample(t, u, du, ddu);
  return u;
}

Eigen::Isometry3d TaskLine::sample(double t) const noexcept {
  const double u = progress(t);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = p0_ + u * (p1_ - p0_);
  T.linear() = telearm::slerp(q0_, q1_, u).toRotationMatrix();
  return T;
}

namespace {

// Quaternion log/exp for unit quaternions (pure-vector log).
Eigen::Vector3d qlog(const Eigen::Quaterniond& q) {
  const double vn = q.vec().norm();
  if (vn < 1e-15) return Eigen::Vector3d::Zero();
  return q.vec() / vn * std::atan2(vn, q.w());
}

Eigen::Quaterniond qexp(const Eigen::Vector3d& v) {
  const double a = v.norm();
  if (a < 1e-15) return Eigen::Quaterniond::Identity();
  Eigen::Quaterniond q;
  q.w() = std::cos(a);
  q.vec() = v / a * std::sin(a);
  return q;
}

}  // namespace

SquadPath::SquadPath(std::vector<Eigen::Quaterniond> waypoints) : q_(std::move(waypoints)) {
  if (q_.size() < 2) throw std::invalid_argument(fmt::format("SQUAD needs at least 2 orientation waypoints, got {}", q_.size()));
  for (auto& q : q_) {
    if (!q.coeffs().allFinite() || q.norm() < 1e-9) throw std::invalid_argument("SQUAD waypoints must be finite, non-zero quaternions");
    q.normalize();
  }
  for (size_t i = 1; i < q_.size(); ++i)
    if (q_[i - 1].dot(q_[i]) < 0) q_[i].coeffs() = -q_[i].coeffs();
  s_.resize(q_.size());
  s_.front() = q_.front();
  s_.back() = q_.back();
  for (size_t i = 1; i + 1 < q_.size(); ++i) {
    const Eigen::Quaterniond inv = q_[i].conjugate();
    const Eigen::Vector3d l = qlog(inv * q_[i + 1]) + qlog(inv * q_[i - 1]);
    s_[i] = q_[i] * qexp(-0.25 * l);
  }
}

Eigen::Quaterniond SquadPath::sample(double u) const noexcept {
  u = std::clamp(u, 0.0, static_cast<double>(segments()));
  size_t i = std::min(static_cast<size_t>(u), q_.size() - 2);
  const double h = u - static_cast<double>(i);
  // squad = slerp(slerp(q_i, q_i+1, h), slerp(s_i, s_i+1, h), 2h(1 - h)); the raw (not
  // shortest-arc) slerp keeps the construction's continuity.
  auto raw_slerp = [](const Eigen::Quaterniond& a, const Eigen::Quaterniond& b, double t) {
    const double d = std::clamp(a.dot(b), -1.0, 1.0);
    const double th = std::acos(d);
    if (std::abs(th) < 1e-12) return a;
    const double sn = std::sin(th);
    return Eigen::Quaterniond(a.coeffs() * (std::sin((1 - t) * th) / sn) + b.coeffs() * (std::sin(t * th) / sn));
  };
  const Eigen::Quaterniond outer = raw_slerp(q_[i], q_[i + 1], h);
  const Eigen::Quaterniond inner = raw_slerp(s_[i], s_[i + 1], h);
  return raw_slerp(outer, inner, 2 * h * (1 - h)).normalized();
}

}  // namespace telearm::motion
