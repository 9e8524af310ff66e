// Closed-form IK for the thesis arm family. Derivation and the singular-case choices are in
// docs/kinematics.md; the structure follows docs/thesis.md §3 (wrist centre, planar 2R, node line for the
// wrist), but with atan2 everywhere and every branch kept.
#include "telearm/kinematics/ik_analytic.hpp"

#include "telearm/kinematics/fast_trig.hpp"
#include "telearm/kinematics/rotation.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

namespace telearm {

const char* to_string(Reachability r) noexcept {
  switch (r) {
    case Reachability::exact: return "exact";
    case Reachability::orientation_adjusted: return "orientation_adjusted";
    case Reachability::position_clamped: return "position_clamped";
    case Reachability::unreachable: return "unreachable";
  }
  return "unreachable";
}

const char* to_string(BranchStatus s) noexcept {
  switch (s) {
    case BranchStatus::valid: return "valid";
    case BranchStatus::unreachable: return "unreachable";
    case BranchStatus::outside_limits: return "outside_limits";
  }
  return "unreachable";
}

int IkResult::valid_count() const noexcept {
  int n = 0;
  for (int i = 0; i < branch_count; ++i) n += status[static_cast<size_t>(i)] == BranchStatus::valid;
  return n;
}

std::optional<SphericalWristArm> spherical_wrist_arm_of(const RobotModel& model) {
  const auto& joints = model.joints();
  if (joints.size() != 6 || model.dh_convention() != DhConvention::standard || !model.tool_is_identity()) return std::nullopt;
  constexpr double h = M_PI / 2, tol = 1e-12;
  const std::array<double, 6> alpha = {h, 0, -h, h, h, 0};
  SphericalWristArm arm;
  for (size_t i = 0; i < 6; ++i) {
    const Joint& j = joints[i];
    if (!j.dh) return std::nullopt;
    const DhRow& r = *j.dh;
    if (std::abs(r.alpha_rad - alpha[i]) > tol) return std::nullopt;
    if (j.type == JointType::prismatic) return std::nullopt;
    if (j.type == JointType::fixed && (i != 3 || std::abs(j.fixed_value + r.theta_offset_rad) > tol)) return std::nullopt;
    const bool a_ok = (i == 1 || i == 2) ? true : std::abs(r.a_mm) <= tol;
    const bool d_ok = (i == 0 || i == 5) ? true : std::abs(r.d_mm) <= tol;
    if (!a_ok || !d_ok) return std::nullopt;
    arm.theta_offset_rad[i] = j.type == JointType::fixed ? 0.0 : r.theta_offset_rad;
    arm.min_rad[i] = j.min;
    arm.max_rad[i] = j.max;
  }
  arm.five_dof = joints[3].type == JointType::fixed;
  arm.d1_mm = joints[0].dh->d_mm;
  arm.a2_mm = joints[1].dh->a_mm;
  arm.a3_mm = joints[2].dh->a_mm;
  arm.d6_mm = joints[5].dh->d_mm;
  if (!(arm.a2_mm > 0 && arm.a3_mm > 0)) return std::nullopt;
  return arm;
}

AnalyticIk::AnalyticIk(const RobotModel& model) {
  auto arm = spherical_wrist_arm_of(model);
  if (!arm)
    throw std::invalid_argument(fmt::format(
        "model '{}' is not of the closed-form family (standard DH, alpha = 90/0/-90/90/90/0 deg, "
        "a = 0/a2/a3/0/0/0, d = d1/0/0/0/0/d6, no tool offset); use the numeric IK",
        model.name()));
  arm_ = *arm;
}

namespace {

constexpr double kTwoPi = 2 * M_PI;

// Minimal rotation taking unit vector `from` to unit vector `to` (about from x to).
Eigen::Matrix3d rotation_between(const Eigen::Vector3d& from, const Eigen::Vector3d& to,
                                 const Eigen::Vector3d& fallback_axis) noexcept {
  const Eigen::Vector3d axis = from.cross(to);
  const double s = axis.norm(), c = from.dot(to);
  if (s < 1e-15) {
    if (c > 0) return Eigen::Matrix3d::Identity();
    return Eigen::AngleAxisd(M_PI, fallback_axis.normalized()).toRotationMatrix();
  }
  return Eigen::AngleAxisd(std::atan2(s, c), axis / s).toRotationMatrix();
}

// Rotates unit `a` in the plane of (a, b) so that its angle to unit `b` becomes `gamma`.
Eigen::Vector3d set_angle_to(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double gamma,
                             const Eigen::Vector3d& fallback_perp) noexcept {
  Eigen::Vector3d u = a - a.dot(b) * b;
  const double n = u.norm();
  u = n > 1e-12 ? Eigen::Vector3d(u / n) : fallback_perp;
  return std::cos(gamma) * b + std::sin(gamma) * u;
}

// Any unit vector perpendicular to unit v.
Eigen::Vector3d perpendicular(const Eigen::Vector3d& v) noexcept {
  const Eigen::Vector3d t = std::abs(v.z()) < 0.9 ? Eigen::Vector3d::UnitZ() : Eigen::Vector3d::UnitX();
  return v.cross(t).normalized();
}

// Nearest representative of `angle` to `seed` (mod 2 pi) inside [lo, hi]; ok = false if none.
double unwrap_into_limits(double angle, double seed, double lo, double hi, bool& ok) noexcept {
  constexpr double tol = 1e-10;
  const double base = angle + kTwoPi * fast_round((seed - angle) * (1.0 / kTwoPi));
  ok = true;
  if (base >= lo - tol && base <= hi + tol) return std::clamp(base, lo, hi);  // the usual case
  // The representative nearest the seed is outside the limits: the next ones out, nearest first.
  const double first = base < lo ? base + kTwoPi : base - kTwoPi;
  const double second = base < lo ? base - kTwoPi : base + kTwoPi;
  for (double cand : {first, second, first + (first - base), second + (second - base)})
    if (cand >= lo - tol && cand <= hi + tol) return std::clamp(cand, lo, hi);
  ok = false;
  return base;
}

// sqrt(x^2 + y^2) without std::hypot's overflow care (a libm call): lengths here are mm and
// unit-vector components, far from overflow.
inline double norm2(double x, double y) noexcept { return std::sqrt(x * x + y * y); }

// Writes branch `slot` from its DH angles: unwrap toward the seed inside the limits, status,
// and nearest-so-far bookkeeping.
inline void store_branch(const SphericalWristArm& A, const std::array<double, 6>& t, const std::array<double, 6>& seed6,
                         bool reachable, int slot, IkResult& out, double& best_dist) noexcept {
  JointArray& q = out.q[static_cast<size_t>(slot)];
  bool in_limits = true;
  double dist = 0;
  size_t k = 0;
  for (size_t i = 0; i < 6; ++i) {
    if (i == 3 && A.five_dof) continue;
    bool ok;
    const double v = unwrap_into_limits(t[i] - A.theta_offset_rad[i], seed6[i], A.min_rad[i], A.max_rad[i], ok);
    in_limits &= ok;
    q[k++] = v;
    dist += (v - seed6[i]) * (v - seed6[i]);
  }
  const BranchStatus st = !reachable ? BranchStatus::unreachable : in_limits ? BranchStatus::valid : BranchStatus::outside_limits;
  out.status[static_cast<size_t>(slot)] = st;
  if (st == BranchStatus::valid && dist < best_dist) {
    best_dist = dist;
    out.nearest = slot;
  }
}

// The five-joint arm's branches (q4 = 0): two atan2 per shoulder/elbow pair.
void solve_branches_five(const SphericalWristArm& A, const Eigen::Matrix3d& R, double t1, double c1, double s1,
                         double r_front, double h, double rho2, double D, double s3_abs, double t3_up,
                         const std::array<double, 6>& seed6, bool reachable, IkResult& out, double& best_dist) noexcept {
  const double a2 = A.a2_mm, a3 = A.a3_mm;
  const Eigen::Vector3d a = R.col(2), n = R.col(0);
  for (int shoulder = 0; shoulder < 2; ++shoulder) {
    const double sg = shoulder == 0 ? 1.0 : -1.0;
    const double c1b = sg * c1, s1b = sg * s1, r = sg * r_front;
    const double t1b = shoulder == 0 ? t1 : t1 + M_PI;
    for (int elbow = 0; elbow < 2; ++elbow) {
      const double s3 = elbow == 0 ? s3_abs : -s3_abs;
      const double t3 = elbow == 0 ? t3_up : -t3_up;
      // q2 = atan2(h, r) - atan2(a3 s3, a2 + a3 c3); |(a2 + a3 c3, a3 s3)| = |(r, h)| = rho.
      const double k1 = a2 + a3 * D, k2 = a3 * s3;
      double c2, s2, t2;
      if (rho2 > 1e-18) {
        c2 = (r * k1 + h * k2) / rho2;
        s2 = (h * k1 - r * k2) / rho2;
        t2 = fast_atan2(s2, c2);
      } else {  // wrist centre on the shoulder (a2 = a3): q2 is free, keep the seed's
        t2 = seed6[1] + A.theta_offset_rad[1];
        fast_sincos(t2, s2, c2);
      }
      const double c23 = c2 * D - s2 * s3, s23 = s2 * D + c2 * s3;
      Eigen::Matrix3d R03;
      R03 << c1b * c23, -s1b, -c1b * s23,
             s1b * c23, c1b, -s1b * s23,
             s23, 0, c23;
      std::array<double, 6> t{t1b, t2, t3, 0, 0, 0};
      const Eigen::Vector3d a3v = R03.transpose() * a;  // (s5, 0, -c5)
      const Eigen::Vector3d n3 = R03.transpose() * n;
      t[4] = fast_atan2(a3v.x(), -a3v.z());
      const double l = norm2(a3v.x(), a3v.z());
      const double c5 = -a3v.z() / l, s5 = a3v.x() / l;
      t[5] = fast_atan2(-n3.y(), c5 * n3.x() + s5 * n3.z());
      store_branch(A, t, seed6, reachable, shoulder * 2 + elbow, out, best_dist);
    }
  }
}

// Joint i of two branches unwrapped toward the seed inside its limits (the lanes of v), with
// their squared distances and whether each found a representative within the limits.
struct Unwrapped2 {
  v2d v, d2;
  bool ok[2];
};
[[gnu::always_inline]] inline Unwrapped2 unwrap2(const SphericalWristArm& A, size_t i, v2d dh_angle,
                                                 const std::array<double, 6>& seed6) noexcept {
  constexpr double tol = 1e-10;
  const double seed = seed6[i], lo = A.min_rad[i], hi = A.max_rad[i];
  const v2d angle = dh_angle - A.theta_offset_rad[i];
  const v2d k = ((seed - angle) * (1.0 / kTwoPi) + 6755399441055744.0) - 6755399441055744.0;  // fast_round
  const v2d base = angle + kTwoPi * k;
  const v2i inside = trig_detail::mask_and(base >= lo - tol, base <= hi + tol);
  Unwrapped2 u;
  u.ok[0] = u.ok[1] = true;
  if (all_lanes(inside)) [[likely]] {  // the usual case: clamp into [lo, hi]
    const v2d lov{lo, lo}, hiv{hi, hi};
    u.v = std::bit_cast<v2d>(_mm_min_pd(_mm_max_pd(std::bit_cast<__m128d>(base), std::bit_cast<__m128d>(lov)),
                                        std::bit_cast<__m128d>(hiv)));
  } else {
    for (int e = 0; e < 2; ++e) u.v[e] = unwrap_into_limits(angle[e], seed, lo, hi, u.ok[e]);
  }
  u.d2 = (u.v - seed) * (u.v - seed);
  return u;
}

// Writes six-joint slots `slot` and `slot + 1` (the two wrists of one shoulder/elbow pair):
// lane `l1` of q1, lane `l23` of q2 and q3 shared, the wrist's DH angles in the lanes of t4, t5, t6.
inline void store_wrist_pair(const SphericalWristArm& A, const Unwrapped2& u0, int l1, const Unwrapped2& u1,
                             const Unwrapped2& u2, int l23, v2d t4, v2d t5, v2d t6, const std::array<double, 6>& seed6,
                             bool reachable, int slot, IkResult& out, double& best_dist) noexcept {
  const Unwrapped2 u3 = unwrap2(A, 3, t4, seed6), u4 = unwrap2(A, 4, t5, seed6), u5 = unwrap2(A, 5, t6, seed6);
  const double d012 = (u0.d2[l1] + u1.d2[l23]) + u2.d2[l23];
  const v2d dist = ((d012 + u3.d2) + u4.d2) + u5.d2;
  const bool ok012 = u0.ok[l1] & u1.ok[l23] & u2.ok[l23];
  for (int w = 0; w < 2; ++w) {
    JointArray& q = out.q[static_cast<size_t>(slot + w)];
    q[0] = u0.v[l1];
    q[1] = u1.v[l23];
    q[2] = u2.v[l23];
    q[3] = u3.v[w];
    q[4] = u4.v[w];
    q[5] = u5.v[w];
    const bool in_limits = ok012 & u3.ok[w] & u4.ok[w] & u5.ok[w];
    const BranchStatus st = !reachable ? BranchStatus::unreachable : in_limits ? BranchStatus::valid : BranchStatus::outside_limits;
    out.status[static_cast<size_t>(slot + w)] = st;
    // Selects, not a branch: which slot is nearest is as random as the target.
    const bool better = (st == BranchStatus::valid) & (dist[w] < best_dist);
    best_dist = better ? dist[w] : best_dist;
    out.nearest = better ? slot + w : out.nearest;
  }
}

// Writes the four six-joint slots `slot` .. `slot + 3` of one shoulder (slot = slot + 2 elbow
// + wrist): lane `l1` of q1; q2, q3 and the wrist's DH angles t4, t5, t6 with the elbows as
// lanes. The same arithmetic as store_wrist_pair per slot, the unwrapping vectorised over the
// elbows instead of the wrists (no lane shuffles before it).
inline void store_shoulder(const SphericalWristArm& A, const Unwrapped2& u0, int l1, const Unwrapped2& u1,
                           const Unwrapped2& u2, v2d t4, v2d t5, v2d t6, const std::array<double, 6>& seed6,
                           bool reachable, int slot, IkResult& out, double& best_dist) noexcept {
  const Unwrapped2 u3[2] = {unwrap2(A, 3, t4, seed6), unwrap2(A, 3, t4 + M_PI, seed6)};
  const Unwrapped2 u4[2] = {unwrap2(A, 4, t5, seed6), unwrap2(A, 4, -t5, seed6)};
  const Unwrapped2 u5[2] = {unwrap2(A, 5, t6, seed6), unwrap2(A, 5, t6 + M_PI, seed6)};
  const v2d d012 = (u0.d2[l1] + u1.d2) + u2.d2;
  const v2d dist[2] = {((d012 + u3[0].d2) + u4[0].d2) + u5[0].d2, ((d012 + u3[1].d2) + u4[1].d2) + u5[1].d2};
  for (int e = 0; e < 2; ++e) {
    const bool ok012 = u0.ok[l1] & u1.ok[e] & u2.ok[e];
    for (int w = 0; w < 2; ++w) {
      const int s = slot + 2 * e + w;
      JointArray& q = out.q[static_cast<size_t>(s)];
      q[0] = u0.v[l1];
      q[1] = u1.v[e];
      q[2] = u2.v[e];
      q[3] = u3[w].v[e];
      q[4] = u4[w].v[e];
      q[5] = u5[w].v[e];
      const bool in_limits = ok012 & u3[w].ok[e] & u4[w].ok[e] & u5[w].ok[e];
      const BranchStatus st = !reachable ? BranchStatus::unreachable : in_limits ? BranchStatus::valid : BranchStatus::outside_limits;
      out.status[static_cast<size_t>(s)] = st;
      const bool better = (st == BranchStatus::valid) & (dist[w][e] < best_dist);
      best_dist = better ? dist[w][e] : best_dist;
      out.nearest = better ? s : out.nearest;
    }
  }
}

inline v2d vsqrt(v2d x) noexcept { return std::bit_cast<v2d>(_mm_sqrt_pd(std::bit_cast<__m128d>(x))); }

// The entries of R36 = R03^T R the wrist angles need, for both elbow lanes of one shoulder:
// R03 = [[c1 c23, -s1, -c1 s23], [s1 c23, c1, -s1 s23], [s23, 0, c23]], so with
// m_j = c1 R0j + s1 R1j:  R36(0, j) = c23 m_j + s23 R2j,  R36(1, j) = c1 R1j - s1 R0j,
// R36(2, j) = c23 R2j - s23 m_j; and s5 = |(R36(0,2), R36(1,2))|, c5 = -R36(2,2).
struct WristRows {
  v2d A00, A20, A02, A22, s5, c5;
  double n0, n2;
};
inline WristRows wrist_rows(v2d c23, v2d s23, double c1, double s1, const Eigen::Matrix3d& R) noexcept {
  const double R00 = R(0, 0), R10 = R(1, 0), R20 = R(2, 0), R02 = R(0, 2), R12 = R(1, 2), R22 = R(2, 2);
  const double m0 = c1 * R00 + s1 * R10, m2 = c1 * R02 + s1 * R12;
  WristRows w;
  w.n0 = c1 * R10 - s1 * R00;
  w.n2 = c1 * R12 - s1 * R02;
  w.A00 = c23 * m0 + s23 * R20;
  w.A20 = c23 * R20 - s23 * m0;
  w.A02 = c23 * m2 + s23 * R22;
  w.A22 = c23 * R22 - s23 * m2;
  w.s5 = vsqrt(w.A02 * w.A02 + w.n2 * w.n2);
  w.c5 = -w.A22;
  return w;
}

// q6 exactly for that q4 and q5: Rz(q6) = (R34 R45)^T R36, first column (atan2(m10, m00)).
// Reading q6 from R36's third row instead would lose digits as s5 -> 0 (its entries scale with s5).
inline void q6_args(const WristRows& w, v2d c4, v2d s4, v2d& m00, v2d& m10) noexcept {
  m00 = (c4 * w.c5) * w.A00 + (s4 * w.c5) * w.n0 + w.s5 * w.A20;
  m10 = s4 * w.A00 - c4 * w.n0;
}

// The six-joint arm's eight branches, both shoulders solved directly: the path for the cases
// solve_branches_six_derived declines (singular wrist, wrist centre on the shoulder), where
// each shoulder's q4 or q2 keeps the seed's. The two elbows of one shoulder run as the two lanes of
// v2d, so each of q2, q5, q4, q6 costs one atan2 pair per shoulder; R36 = R03^T R shares the
// shoulder's part between them, and the flipped wrist reuses the pair (q4 + pi, -q5, q6 + pi).
void solve_branches_six(const SphericalWristArm& A, const Eigen::Matrix3d& R, double t1, double c1, double s1,
                        double r_front, double h, double rho2, double D, double s3_abs, double t3_up,
                        const std::array<double, 6>& seed6, bool reachable, IkResult& out, double& best_dist) noexcept {
  const double a2 = A.a2_mm, a3 = A.a3_mm;
  const double k1 = a2 + a3 * D;
  const v2d s3{s3_abs, -s3_abs};  // lanes: elbow 0, elbow 1
  const v2d k2 = a3 * s3;
  // q1 of both shoulders and q3 of both elbows, unwrapped once for all the slots sharing them.
  const Unwrapped2 u0 = unwrap2(A, 0, v2d{t1, t1 + M_PI}, seed6);
  const Unwrapped2 u2 = unwrap2(A, 2, v2d{t3_up, -t3_up}, seed6);
  for (int shoulder = 0; shoulder < 2; ++shoulder) {
    // The back shoulder is q1 + pi: c1, s1 and r negated.
    const double sg = shoulder == 0 ? 1.0 : -1.0;
    const double c1b = sg * c1, s1b = sg * s1, r = sg * r_front;
    // q2 = atan2(h, r) - atan2(a3 s3, a2 + a3 c3); |(a2 + a3 c3, a3 s3)| = |(r, h)| = rho.
    v2d c2, s2, t2;
    if (rho2 > 1e-18) {
      c2 = (r * k1 + h * k2) / rho2;
      s2 = (h * k1 - r * k2) / rho2;
      t2 = fast_atan2_2(s2, c2);
    } else {  // wrist centre on the shoulder (a2 = a3): q2 is free, keep the seed's
      const double t2s = seed6[1] + A.theta_offset_rad[1];
      double sv, cv;
      fast_sincos(t2s, sv, cv);
      c2 = v2d{cv, cv};
      s2 = v2d{sv, sv};
      t2 = v2d{t2s, t2s};
    }
    const v2d c23 = c2 * D - s2 * s3, s23 = s2 * D + c2 * s3;
    const WristRows w = wrist_rows(c23, s23, c1b, s1b, R);
    const v2d s5 = w.s5, c5 = w.c5;
    // q4 from the approach; on the singular set (q5 = 0 or pi) only q4 -/+ q6 is defined,
    // so keep the seed's q4.
    v2d c4 = w.A02 / s5, s4 = w.n2 / s5;
    const v2i regular = s5 > 1e-12;
    const bool singular = !all_lanes(regular);
    const double t4_seed = seed6[3] + A.theta_offset_rad[3];
    if (singular) [[unlikely]] {
      double sv, cv;
      fast_sincos(t4_seed, sv, cv);
      for (int e = 0; e < 2; ++e)
        if (!regular[e]) {
          c4[e] = cv;
          s4[e] = sv;
        }
    }
    const v2d t5 = fast_atan2_2(s5, c5);
    v2d t4 = fast_atan2_2(s4, c4);
    if (singular) [[unlikely]] {
      for (int e = 0; e < 2; ++e)
        if (!regular[e]) t4[e] = t4_seed;
    }
    v2d m00, m10;
    q6_args(w, c4, s4, m00, m10);
    const v2d t6 = fast_atan2_2(m10, m00);
    const Unwrapped2 u1 = unwrap2(A, 1, t2, seed6);
    // The flipped wrist (q4 + pi, -q5, q6 + pi) reaches the same orientation. At the
    // singular set this also puts the seed's q4 + pi in the second slot.
    for (int e = 0; e < 2; ++e)
      store_wrist_pair(A, u0, shoulder, u1, u2, e, v2d{t4[e], t4[e] + M_PI}, v2d{t5[e], -t5[e]}, v2d{t6[e], t6[e] + M_PI},
                       seed6, reachable, shoulder * 4 + e * 2, out, best_dist);
  }
}

// The six-joint arm's eight branches with the back shoulder derived from the front one.
// With t1' = t1 + pi the back shoulder's elbow e has c2' = -c2, s2' = s2 of the front elbow
// 1 - e (bit for bit: the same products, negated), so t23' = pi - t23 and
// R36' = Rx(pi) R36 of that front branch, whose wrist is (t4, t5, t6) -> (-t4, pi - t5, t6 - pi).
// The wrist's atan2 then run for the front shoulder's two elbow lanes only (three pairs
// instead of six). Returns false, writing nothing, where the derivation does not hold: the
// wrist singular (q4 keeps the seed's, on both shoulders) or the wrist centre on the shoulder
// (q2 keeps the seed's); solve_branches_six handles those.
bool solve_branches_six_derived(const SphericalWristArm& A, const Eigen::Matrix3d& R, double t1, double c1, double s1,
                                double r, double h, double rho2, double D, double s3_abs, double t3_up,
                                const std::array<double, 6>& seed6, bool reachable, IkResult& out, double& best_dist) noexcept {
  if (!(rho2 > 1e-18)) return false;
  const double a2 = A.a2_mm, a3 = A.a3_mm;
  const double k1 = a2 + a3 * D;
  const v2d s3{s3_abs, -s3_abs};  // lanes: elbow 0, elbow 1
  const v2d k2 = a3 * s3;
  // Front shoulder, as in solve_branches_six.
  const v2d c2 = (r * k1 + h * k2) / rho2, s2 = (h * k1 - r * k2) / rho2;
  const v2d c23 = c2 * D - s2 * s3, s23 = s2 * D + c2 * s3;
  const WristRows w = wrist_rows(c23, s23, c1, s1, R);
  const v2d s5 = w.s5, c5 = w.c5;
  if (!all_lanes(s5 > 1e-12)) [[unlikely]]
    return false;
  const v2d c4 = w.A02 / s5, s4 = w.n2 / s5;
  v2d m00, m10;
  q6_args(w, c4, s4, m00, m10);
  const v2d t2 = fast_atan2_2(s2, c2), t5 = fast_atan2_2(s5, c5), t4 = fast_atan2_2(s4, c4), t6 = fast_atan2_2(m10, m00);
  // Back shoulder, elbow e from front elbow 1 - e (lanes swapped): atan2(s, -c), atan2(-s, c),
  // atan2(-s, -c) of the front angles, kept in atan2's range and with its choice for a zero
  // sine (pi or 0, never -pi), so the results are the ones the direct atan2 would give.
  using trig_detail::select;
  const auto swap = [](v2d x) { return v2d{x[1], x[0]}; };
  const v2d t2s = swap(t2), t4s = swap(t4), t5s = swap(t5), t6s = swap(t6);
  const v2d t2b = select(t2s >= 0.0, M_PI - t2s, -M_PI - t2s);
  const v2d t4b = select(swap(s4) == 0.0, t4s, -t4s);
  const v2d t5b = M_PI - t5s;
  const v2d t6b = select(t6s > 0.0, t6s - M_PI, t6s + M_PI);
  const Unwrapped2 u0 = unwrap2(A, 0, v2d{t1, t1 + M_PI}, seed6);
  const Unwrapped2 u2 = unwrap2(A, 2, v2d{t3_up, -t3_up}, seed6);
  const Unwrapped2 u1f = unwrap2(A, 1, t2, seed6), u1b = unwrap2(A, 1, t2b, seed6);
  // Slots in order (the nearest slot's tie-break is the first one).
  store_shoulder(A, u0, 0, u1f, u2, t4, t5, t6, seed6, reachable, 0, out, best_dist);
  store_shoulder(A, u0, 1, u1b, u2, t4b, t5b, t6b, seed6, reachable, 4, out, best_dist);
  return true;
}

}  // namespace

void AnalyticIk::solve(const Eigen::Isometry3d& T_target, std::span<const double> seed, IkResult& out) const noexcept {
  const SphericalWristArm& A = arm_;
  const bool five = A.five_dof;
  out.dof = five ? 5 : 6;
  out.branch_count = five ? 4 : 8;
  out.nearest = -1;
  // seed in DH order (q4 = 0 for the five-joint arm)
  std::array<double, 6> seed6{};
  for (int i = 0, k = 0; i < 6; ++i) {
    if (five && i == 3) continue;
    seed6[static_cast<size_t>(i)] = static_cast<size_t>(k) < seed.size() ? seed[static_cast<size_t>(k)] : 0.0;
    ++k;
  }

  const Eigen::Vector3d S(0, 0, A.d1_mm);  // shoulder centre
  Eigen::Vector3d P = T_target.translation();
  Eigen::Matrix3d R = T_target.linear();
  Reachability reach = Reachability::exact;

  // The five-joint arm's approach always lies in the vertical plane through the base axis and
  // the tool point; project the requested approach into it (the nearest direction there).
  Eigen::Vector3d plane_normal = Eigen::Vector3d::Zero();
  double plane_azimuth = 0;
  if (five) {
    const Eigen::Vector3d a = R.col(2);
    if (std::hypot(P.x(), P.y()) > 1e-9) plane_azimuth = std::atan2(P.y(), P.x());
    else if (std::hypot(a.x(), a.y()) > 1e-12) plane_azimuth = std::atan2(a.y(), a.x());
    else plane_azimuth = seed6[0] + A.theta_offset_rad[0];
    plane_normal = Eigen::Vector3d(-std::sin(plane_azimuth), std::cos(plane_azimuth), 0);
    Eigen::Vector3d a_in = a - a.dot(plane_normal) * plane_normal;
    const double n = a_in.norm();
    a_in = n > 1e-12 ? Eigen::Vector3d(a_in / n) : Eigen::Vector3d(0, 0, -1);
    const Eigen::Matrix3d Q = rotation_between(a, a_in, plane_normal.cross(a_in));
    R = Q * R;
    // Below 1e-9 rad the request was in the plane up to the rounding of its azimuth.
    if (rotation_distance_rad(Eigen::Matrix3d::Identity(), Q) > 1e-9) reach = Reachability::orientation_adjusted;
  }

  // Restricted workspace: the wrist centre w = P - d6 a must lie in the shell
  // r_in <= |w - S| <= r_out. Keep P and turn the approach minimally toward (or away from) the
  // shoulder when it does not (the thesis's cone, exact); if no approach works, P itself is out
  // of reach and moves to the nearest reachable point.
  {
    const double r_out = A.a2_mm + A.a3_mm, r_in = std::abs(A.a2_mm - A.a3_mm), d6 = A.d6_mm;
    const Eigen::Vector3d b = P - S;
    const double B = b.norm();
    const Eigen::Vector3d a = R.col(2);
    // Only the rare degenerate turns need these (computed there, not on every solve).
    const auto fallback_perp = [&] { return five ? Eigen::Vector3d(plane_normal.cross(b.normalized())) : perpendicular(B > 1e-12 ? Eigen::Vector3d(b / B) : a); };
    const auto turn_axis_hint = [&] { return five ? plane_normal : perpendicular(a); };
    if (B > r_out + d6 || B < r_in - d6 || B < 1e-12) {
      Eigen::Vector3d b_hat = B > 1e-12 ? Eigen::Vector3d(b / B) : Eigen::Vector3d(std::cos(plane_azimuth), std::sin(plane_azimuth), 0);
      const double B_new = B > r_out + d6 ? r_out + d6 : std::max(r_in - d6, 0.0);
      // Fully stretched (or folded) along b_hat: approach radial outward (inward when folded).
      const Eigen::Vector3d a_new = B > r_out + d6 || B_new <= 0 ? b_hat : Eigen::Vector3d(-b_hat);
      P = S + B_new * b_hat;
      R = rotation_between(a, a_new, turn_axis_hint()) * R;
      reach = Reachability::position_clamped;
    } else {
      const Eigen::Vector3d b_hat = b / B;
      const double cos_ab = a.dot(b_hat);
      const double c_min = (B * B + d6 * d6 - r_out * r_out) / (2 * B * d6);
      const double c_max = (B * B + d6 * d6 - r_in * r_in) / (2 * B * d6);
      double gamma = -1;
      if (cos_ab < c_min) gamma = std::acos(std::clamp(c_min, -1.0, 1.0));
      else if (cos_ab > c_max) gamma = std::acos(std::clamp(c_max, -1.0, 1.0));
      if (gamma >= 0) {
        const Eigen::Vector3d a_new = set_angle_to(a, b_hat, gamma, fallback_perp());
        R = rotation_between(a, a_new, turn_axis_hint()) * R;
        if (reach == Reachability::exact) reach = Reachability::orientation_adjusted;
      }
    }
  }

  out.T_base_tool_solved.linear() = R;
  out.T_base_tool_solved.translation() = P;
  out.position_residual_mm = reach == Reachability::exact ? 0.0 : (P - T_target.translation()).norm();
  out.orientation_residual_rad = reach == Reachability::exact ? 0.0 : rotation_distance_rad(T_target.linear(), R);

  const Eigen::Vector3d a = R.col(2);
  const Eigen::Vector3d w = P - A.d6_mm * a;
  const double wxy = norm2(w.x(), w.y());
  // Everything below is algebra on cosines and sines; the only transcendental calls are the
  // atan2 that turn them into joint angles (inlined), so all branches together cost about
  // as much as a handful of libm calls.
  //
  // q1 of the front shoulder branch (DH theta); the back branch is q1 + pi (c1, s1 negated).
  // On the base axis q1 is free: keep the seed's (five joints: the approach plane's).
  const bool on_axis = !(wxy > 1e-9);
  double t1 = 0, c1, s1;
  if (!on_axis) {
    c1 = w.x() / wxy;
    s1 = w.y() / wxy;
  } else {
    t1 = five ? plane_azimuth : seed6[0] + A.theta_offset_rad[0];
    fast_sincos(t1, s1, c1);
  }
  const double a2 = A.a2_mm, a3 = A.a3_mm, h = w.z() - A.d1_mm;
  const double r_front = c1 * w.x() + s1 * w.y();
  const double rho2 = r_front * r_front + h * h;  // |w - shoulder|^2, the same for both shoulders
  double D = (rho2 - a2 * a2 - a3 * a3) / (2 * a2 * a3);  // cos q3
  const bool reachable = std::abs(D) <= 1 + 1e-9;
  D = std::clamp(D, -1.0, 1.0);
  const double s3_abs = std::sqrt(std::max(0.0, 1 - D * D));
  // q1 (front shoulder) and q3 (elbow up) in one atan2 pair.
  const v2d t13 = fast_atan2_2(v2d{on_axis ? 0.0 : w.y(), s3_abs}, v2d{on_axis ? 1.0 : w.x(), D});
  if (!on_axis) t1 = t13[0];
  const double t3_up = t13[1];

  double best_dist = INFINITY;
  if (five) {
    solve_branches_five(A, R, t1, c1, s1, r_front, h, rho2, D, s3_abs, t3_up, seed6, reachable, out, best_dist);
  } else {
    if (!solve_branches_six_derived(A, R, t1, c1, s1, r_front, h, rho2, D, s3_abs, t3_up, seed6, reachable, out, best_dist))
      solve_branches_six(A, R, t1, c1, s1, r_front, h, rho2, D, s3_abs, t3_up, seed6, reachable, out, best_dist);
  }
  // Unused slots and entries past dof read as zeros and 'unreachable', never stale values.
  static_assert(kMaxDof == 8);  // entries 5 (five joints), 6 and 7 past dof, as stores, not memset calls
  for (int i = 0; i < out.branch_count; ++i) {
    JointArray& q = out.q[static_cast<size_t>(i)];
    if (five) q[5] = 0;
    q[6] = 0;
    q[7] = 0;
  }
  for (int i = out.branch_count; i < kMaxIkBranches; ++i) {
    out.status[static_cast<size_t>(i)] = BranchStatus::unreachable;
    out.q[static_cast<size_t>(i)].fill(0);
  }

  out.reachability = out.nearest < 0 ? Reachability::unreachable : reach;
}

}  // namespace telearm
