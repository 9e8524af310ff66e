// Forward kinematics: every link frame (for the UI and the Jacobian) into a caller-owned
// workspace, and a lean tool-pose path for the control loop. Neither allocates.
// Frames: T_base_link[0] is the base; T_base_link[i + 1] follows row i of model.joints()
// (for DH models, DH frame i + 1); the tool is T_base_link.back() * model.T_flange_tool().
#pragma once

#include "telearm/model/robot_model.hpp"

#include <Eigen/Geometry>

#include <span>
#include <vector>

namespace telearm {

/// Scratch and results for one model; construct once (allocates), reuse every cycle.
struct FkWorkspace {
  explicit FkWorkspace(const RobotModel& model);
  std::vector<Eigen::Isometry3d> T_base_link;    // rows + 1 frames
  std::vector<Eigen::Isometry3d> T_base_motion;  // per row: the frame whose z the joint moves about
  Eigen::Isometry3d T_base_tool = Eigen::Isometry3d::Identity();
};

/// All frames. q has model.dof() entries (rad or mm); asserted in debug builds.
void forward_kinematics(const RobotModel& model, std::span<const double> q, FkWorkspace& ws) noexcept;

/// Tool pose only (the control loop's path).
Eigen::Isometry3d tool_pose(const RobotModel& model, std::span<const double> q) noexcept;

inline std::span<const double> as_span(const Eigen::VectorXd& q) { return {q.data(), static_cast<size_t>(q.size())}; }

}  // namespace telearm
