// Forward kinematics over the model's uniform joint form  T_before * Motion(q) * T_after.
#include "telearm/kinematics/forward_kinematics.hpp"

#include "telearm/kinematics/fast_sincos.hpp"

#include <cassert>

namespace telearm {

FkWorkspace::FkWorkspace(const RobotModel& model)
    : T_base_link(model.joints().size() + 1, Eigen::Isometry3d::Identity()),
      T_base_motion(model.joints().size(), Eigen::Isometry3d::Identity()) {}

namespace {

// T <- T * Rz(theta): only the first two rotation columns change.
inline void post_rotate_z(Eigen::Isometry3d& T, double theta) noexcept {
  double s, c;
  fast_sincos(theta, s, c);
  auto L = T.linear();
  const Eigen::Vector3d x = L.col(0), y = L.col(1);
  L.col(0) = c * x + s * y;
  L.col(1) = c * y - s * x;
}

inline void post_translate_z(Eigen::Isometry3d& T, double d) noexcept {
  T.translation() += d * T.linear().col(2);
}

inline void apply_motion(const Joint& j, double value, Eigen::Isometry3d& T) noexcept {
  if (j.type == JointType::prismatic) post_translate_z(T, value + j.offset);
  else post_rotate_z(T, value + j.offset);
}

}  // namespace

void forward_kinematics(const RobotModel& model, std::span<const double> q, FkWorkspace& ws) noexcept {
  assert(q.size() == static_cast<size_t>(model.dof()));
  const auto& joints = model.joints();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  ws.T_base_link[0] = T;
  size_t k = 0;
  for (size_t i = 0; i < joints.size(); ++i) {
    const Joint& j = joints[i];
    if (!j.before_is_identity) T = T * j.T_before;
    ws.T_base_motion[i] = T;
    apply_motion(j, j.type == JointType::fixed ? j.fixed_value : q[k++], T);
    T = T * j.T_after;
    ws.T_base_link[i + 1] = T;
  }
  ws.T_base_tool = model.tool_is_identity() ? T : T * model.T_flange_tool();
}

Eigen::Isometry3d tool_pose(const RobotModel& model, std::span<const double> q) noexcept {
  assert(q.size() == static_cast<size_t>(model.dof()));
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  size_t k = 0;
  for (const Joint& j : model.joints()) {
    if (!j.before_is_identity) T = T * j.T_before;
    apply_motion(j, j.type == JointType::fixed ? j.fixed_value : q[k++], T);
    T = T * j.T_after;
  }
  return model.tool_is_identity() ? T : T * model.T_flange_tool();
}

}  // namespace telearm
