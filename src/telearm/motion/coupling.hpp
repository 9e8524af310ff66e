// Virtual object coupling (docs/thesis.md §3): grasp an object with the tool and carry it. At grasp time
// the object's pose relative to the tool is fixed, X = A^-1 G (column-vector convention); while
// grasped the object is at A(t) X; on release its pose A_final X is stored.
#pragma once

#include <Eigen/Geometry>

#include <optional>
#include <string>

namespace telearm::motion {

enum class ObjectShape { box, sphere, cylinder };

struct VirtualObject {
  std::string name;
  ObjectShape shape = ObjectShape::box;
  Eigen::Vector3d size_mm = Eigen::Vector3d::Constant(20);  // box: edges; sphere: x = radius; cylinder: x = radius, z = height
  Eigen::Isometry3d T_base_object = Eigen::Isometry3d::Identity();
};

class GraspCoupling {
 public:
  /// Grasps when the tool point is within `max_distance_mm` of the object's origin; returns
  /// false (and changes nothing) otherwise or when something is already grasped.
  bool grasp(VirtualObject& object, const Eigen::Isometry3d& T_base_tool, double max_distance_mm);
  /// Moves the grasped object with the tool (no-op when nothing is grasped).
  void follow(VirtualObject& object, const Eigen::Isometry3d& T_base_tool) const;
  /// Stores the object's final pose and lets go.
  void release(VirtualObject& object, const Eigen::Isometry3d& T_base_tool);
  bool holding() const noexcept { return T_tool_object_.has_value(); }

 private:
  std::optional<Eigen::Isometry3d> T_tool_object_;  // X
};

}  // namespace telearm::motion
