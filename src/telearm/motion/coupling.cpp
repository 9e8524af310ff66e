// Grasp coupling: X = A^-1 G, object = A X (see coupling.hpp).
#include "telearm/motion/coupling.hpp"

namespace telearm::motion {

bool GraspCoupling::grasp(VirtualObject& object, const Eigen::Isometry3d& T_base_tool, double max_distance_mm) {
  if (holding()) return false;
  if ((object.T_base_object.translation() - T_base_tool.translation()).norm() > max_distance_mm) return false;
  T_tool_object_ = T_base_tool.inverse(Eigen::Isometry) * object.T_base_object;
  return true;
}

void GraspCoupling::follow(VirtualObject& object, const Eigen::Isometry3d& T_base_tool) const {
  if (T_tool_object_) object.T_base_object = T_base_tool * *T_tool_object_;
}

void GraspCoupling::release(VirtualObject& object, const Eigen::Isometry3d& T_base_tool) {
  follow(object, T_base_tool);
  T_tool_object_.reset();
}

}  // namespace telearm::motion
