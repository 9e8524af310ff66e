// Orientation conventions: intrinsic Z-Y'-X'' angles (R = Rz(yaw) Ry(pitch) Rx(roll)), the
// thesis's geometric node-line read-out of the same angles, its approach-vector convention,
// quaternions and SLERP. Angles in rad.
#pragma once

#include <Eigen/Geometry>

namespace telearm {

struct ZyxAngles {
  double yaw_rad = 0;    // about z
  double pitch_rad = 0;  // about the new y', in [-pi/2, pi/2]
  double roll_rad = 0;   // about the new x''
};

Eigen::Matrix3d rotation_from_zyx(const ZyxAngles& a) noexcept;

/// atan2 form, exact everywhere. At gimbal lock (|pitch| = 90°, where only yaw ± roll is
/// defined) it reports roll = 0 and puts the whole rotation about z into yaw.
ZyxAngles zyx_from_rotation(const Eigen::Matrix3d& R) noexcept;

/// The thesis's geometric method for frame B seen from frame A (R_AB: columns are x_B, y_B, z_B
/// in A): node line N = z_A x x_B (= y'), L = x_B x N (= z''), x' = N x z_A, angles from acos
/// with the thesis's sign rules. Kept as an independent second implementation; it is undefined
/// at gimbal lock (N = 0), where it returns the atan2 form's answer.
ZyxAngles zyx_node_line(const Eigen::Matrix3d& R_AB) noexcept;

/// The node-line vectors the UI draws (thesis Fig. 4.1), expressed in frame A.
struct NodeLines {
  Eigen::Vector3d N;  // y' (unit; zero at gimbal lock)
  Eigen::Vector3d L;  // z''
  Eigen::Vector3d x_prime;
};
NodeLines node_lines(const Eigen::Matrix3d& R_AB) noexcept;

/// The thesis's tool read-out: the approach vector a plays the role of x0 and n that of z0, i.e.
/// the frame [a, -s, n] = Rz(yaw) Ry(-pitch) Rx(roll). yaw is the approach's azimuth, pitch its
/// elevation (a = (cos p cos y, cos p sin y, sin p), as in docs/thesis.md §3's wrist-centre formula) and
/// roll the rotation about a.
ZyxAngles approach_angles_from_rotation(const Eigen::Matrix3d& R_base_tool) noexcept;
Eigen::Matrix3d rotation_from_approach_angles(const ZyxAngles& a) noexcept;

/// Spherical linear interpolation along the shorter arc; t in [0, 1].
Eigen::Quaterniond slerp(const Eigen::Quaterniond& q0, const Eigen::Quaterniond& q1, double t) noexcept;

/// Angle of the rotation R_a^T R_b, in [0, pi].
double rotation_distance_rad(const Eigen::Matrix3d& R_a, const Eigen::Matrix3d& R_b) noexcept;

/// Wraps an angle into (-pi, pi].
double wrap_to_pi(double angle_rad) noexcept;

}  // namespace telearm
