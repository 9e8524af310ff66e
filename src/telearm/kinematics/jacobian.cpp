// Geometric Jacobian from the motion frames of forward_kinematics().
#include "telearm/kinematics/jacobian.hpp"

#include <Eigen/SVD>

#include <cmath>
#include <limits>

namespace telearm {

void geometric_jacobian(const RobotModel& model, const FkWorkspace& ws, Jacobian& J) noexcept {
  if (J.cols() != model.dof()) J.resize(6, model.dof());
  const Eigen::Vector3d p_tool = ws.T_base_tool.translation();
  const auto& joints = model.joints();
  Eigen::Index col = 0;
  for (size_t i = 0; i < joints.size(); ++i) {
    const Joint& j = joints[i];
    if (j.type == JointType::fixed) continue;
    const Eigen::Vector3d z = ws.T_base_motion[i].linear().col(2);
    if (j.type == JointType::revolute) {
      J.block<3, 1>(0, col) = z.cross(p_tool - ws.T_base_motion[i].translation());
      J.block<3, 1>(3, col) = z;
    } else {
      J.block<3, 1>(0, col) = z;
      J.block<3, 1>(3, col).setZero();
    }
    ++col;
  }
}

double manipulability(const Jacobian& J) {
  const double det = J.cols() >= 6 ? (J * J.transpose()).determinant() : (J.transpose() * J).determinant();
  return std::sqrt(std::max(det, 0.0));
}

double condition_number(const Jacobian& J) {
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(J);
  const auto& s = svd.singularValues();
  const double smin = s[s.size() - 1];
  if (smin <= 0) return std::numeric_limits<double>::infinity();
  return s[0] / smin;
}

}  // namespace telearm
