// Orientation conventions (see rotation.hpp and docs/kinematics.md).
#include "telearm/kinematics/rotation.hpp"

#include <algorithm>
#include <cmath>

namespace telearm {

Eigen::Matrix3d rotation_from_zyx(const ZyxAngles& a) noexcept {
  const double cy = std::cos(a.yaw_rad), sy = std::sin(a.yaw_rad);
  const double cp = std::cos(a.pitch_rad), sp = std::sin(a.pitch_rad);
  const double cr = std::cos(a.roll_rad), sr = std::sin(a.roll_rad);
  Eigen::Matrix3d R;
  R << cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
       sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
       -sp, cp * sr, cp * cr;
  return R;
}

ZyxAngles zyx_from_rotation(const Eigen::Matrix3d& R) noexcept {
  ZyxAngles a;
  const double cp = std::hypot(R(0, 0), R(1, 0));
  a.pitch_rad = std::atan2(-R(2, 0), cp);
  // Below this, yaw and roll are no longer separable in double precision.
  if (cp > 1e-12) {
    a.yaw_rad = std::atan2(R(1, 0), R(0, 0));
    a.roll_rad = std::atan2(R(2, 1), R(2, 2));
  } else {
    a.roll_rad = 0;
    a.yaw_rad = std::atan2(-R(0, 1), R(1, 1));
  }
  return a;
}

NodeLines node_lines(const Eigen::Matrix3d& R_AB) noexcept {
  const Eigen::Vector3d zA = Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d xB = R_AB.col(0);
  NodeLines nl;
  nl.N = zA.cross(xB);
  const double n = nl.N.norm();
  nl.N = n > 1e-12 ? Eigen::Vector3d(nl.N / n) : Eigen::Vector3d::Zero();
  nl.L = xB.cross(nl.N);
  nl.x_prime = nl.N.cross(zA);
  return nl;
}

namespace {
double safe_acos(double c) { return std::acos(std::clamp(c, -1.0, 1.0)); }
}  // namespace

ZyxAngles zyx_node_line(const Eigen::Matrix3d& R_AB) noexcept {
  const NodeLines nl = node_lines(R_AB);
  if (nl.N.isZero()) return zyx_from_rotation(R_AB);
  const Eigen::Vector3d xA = Eigen::Vector3d::UnitX(), yA = Eigen::Vector3d::UnitY(), zA = Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d zB = R_AB.col(2);
  ZyxAngles a;
  a.roll_rad = safe_acos(nl.L.dot(zB));
  if (zB.dot(nl.N) > 0) a.roll_rad = -a.roll_rad;
  a.pitch_rad = safe_acos(nl.L.dot(zA));
  if (nl.L.dot(nl.x_prime) < 0) a.pitch_rad = -a.pitch_rad;
  a.yaw_rad = safe_acos(xA.dot(nl.x_prime));
  if (nl.x_prime.dot(yA) < 0) a.yaw_rad = -a.yaw_rad;
  return a;
}

ZyxAngles approach_angles_from_rotation(const Eigen::Matrix3d& R) noexcept {
  Eigen::Matrix3d M;
  M.col(0) = R.col(2);   // a
  M.col(1) = -R.col(1);  // -s
  M.col(2) = R.col(0);   // n
  // [a, -s, n] = Rz(yaw) Ry(-pitch) Rx(roll): the thesis's pitch is the approach's elevation.
  ZyxAngles z = zyx_from_rotation(M);
  z.pitch_rad = -z.pitch_rad;
  return z;
}

Eigen::Matrix3d rotation_from_approach_angles(const ZyxAngles& a) noexcept {
  const Eigen::Matrix3d M = rotation_from_zyx({a.yaw_rad, -a.pitch_rad, a.roll_rad});
  Eigen::Matrix3d R;
  R.col(0) = M.col(2);
  R.col(1) = -M.col(1);
  R.col(2) = M.col(0);
  return R;
}

Eigen::Quaterniond slerp(const Eigen::Quaterniond& q0, const Eigen::Quaterniond& q1_in, double t) noexcept {
  Eigen::Quaterniond q1 = q1_in;
  double d = q0.dot(q1);
  if (d < 0) {  // q and -q are the same rotation: take the shorter arc
    q1.coeffs() = -q1.coeffs();
    d = -d;
  }
  if (d > 1.0 - 1e-12) {  // nearly equal: normalised lerp avoids 0/0
    Eigen::Quaterniond q(q0.coeffs() * (1 - t) + q1.coeffs() * t);
    return q.normalized();
  }
  const double theta = std::acos(std::min(d, 1.0));
  const double s = std::sin(theta);
  const double w0 = std::sin((1 - t) * theta) / s, w1 = std::sin(t * theta) / s;
  return Eigen::Quaterniond(q0.coeffs() * w0 + q1.coeffs() * w1).normalized();
}

double rotation_distance_rad(const Eigen::Matrix3d& R_a, const Eigen::Matrix3d& R_b) noexcept {
  const Eigen::Matrix3d D = R_a.transpose() * R_b;
  // atan2 of (|sin|, cos) stays accurate at small angles, where acos of the trace would not.
  const Eigen::Vector3d v(D(2, 1) - D(1, 2), D(0, 2) - D(2, 0), D(1, 0) - D(0, 1));
  return std::atan2(0.5 * v.norm(), 0.5 * (D.trace() - 1.0));
}

double wrap_to_pi(double a) noexcept {
  a = std::remainder(a, 2 * M_PI);
  if (a <= -M_PI) a += 2 * M_PI;
  return a;
}

}  // namespace telearm
