// Geometric Jacobian of the tool point in the base frame (rows: linear velocity mm/s, then
// angular velocity rad/s; columns: actuated joints), and the measures the singularity-aware
// speed scaling uses.
#pragma once

#include "telearm/kinematics/forward_kinematics.hpp"

#include <Eigen/Core>

namespace telearm {

using Jacobian = Eigen::Matrix<double, 6, Eigen::Dynamic>;

/// Fills J (resized once to 6 x dof if needed) from the frames already in ws
/// (call forward_kinematics first).
void geometric_jacobian(const RobotModel& model, const FkWorkspace& ws, Jacobian& J) noexcept;

/// Yoshikawa's manipulability sqrt(det(J J^T)) for dof >= 6, sqrt(det(J^T J)) below.
double manipulability(const Jacobian& J);
/// sigma_max / sigma_min of J (infinity when singular). Position rows are in mm, so for a
/// dimensionless number the caller may scale them by a characteristic length first.
double condition_number(const Jacobian& J);

}  // namespace telearm
