// URDF import (through urdfdom): one serial chain of a URDF tree, from a base link to a tip link,
// as a RobotModel in the uniform local-z joint form, with the chain's visual and collision
// shapes. URDF metres become millimetres; angles stay radians.
#pragma once

#include "telearm/model/robot_model.hpp"

#include <string>

namespace telearm {

/// Which chain of the tree to take. Empty names pick the defaults: base = the URDF root,
/// tip = the single leaf below the base (an error naming the leaves when there are several).
struct UrdfChainSelection {
  std::string base_link;
  std::string tip_link;
};

/// Range given to URDF `continuous` joints (rad): two turns, so the IK can unwrap toward a seed
/// on either side and still stay inside the limits.
constexpr double kContinuousJointLimitRad = 2 * M_PI;

/// Parses URDF text. `source` names the document in error messages (a path or "URDF").
/// Throws std::invalid_argument naming the element (link, joint, field) on any bad input:
/// malformed XML, unknown links, a tip not below the base, an ambiguous default tip, mimic,
/// floating or planar joints in the chain, closed loops, zero or non-finite axes, non-finite
/// numbers, limits with lower > upper.
RobotModel model_from_urdf_string(const std::string& xml, const UrdfChainSelection& chain = {},
                                  const std::string& source = "URDF");

/// Reads a URDF file (see model_from_urdf_string).
RobotModel load_urdf_model(const std::string& path, const UrdfChainSelection& chain = {});

/// True for paths that name a URDF file (by the .urdf extension).
bool is_urdf_path(const std::string& path);

}  // namespace telearm
