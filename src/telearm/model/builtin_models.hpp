// The built-in arm models: the thesis arm (docs/thesis.md §2) with six joints, and its five-joint
// prototype with the virtual forearm roll q4 locked at 0.
#pragma once

#include "telearm/model/robot_model.hpp"

#include <string>
#include <vector>

namespace telearm {

/// Thesis link lengths (docs/thesis.md §2), mm.
struct ThesisArmDimensions {
  static constexpr double a2_mm = 136.3;  // upper arm
  static constexpr double a3_mm = 135.7;  // forearm
  static constexpr double d6_mm = 128.2;  // wrist centre to tool point
};

RobotModel thesis_6dof_model();
RobotModel thesis_5dof_model();

/// Names accepted by builtin_model().
std::vector<std::string> builtin_model_names();
/// Throws std::invalid_argument listing the known names when `name` is not one of them.
RobotModel builtin_model(const std::string& name);

}  // namespace telearm
