// URDF export: any RobotModel (DH rows or uniform-form joints) as a URDF document with simple
// geometry (a cylinder per joint axis, a cylinder per link segment), so DH-only arms can be
// loaded by URDF tools and by the station's own importer with the same forward kinematics.
#pragma once

#include "telearm/model/robot_model.hpp"

#include <string>

namespace telearm {

/// The URDF text. Links: base_link, link_1 .. link_n (the child of row i), tool_link (the tool
/// point). Joints keep the model's names; the tool gets a fixed joint "tool_joint". Lengths are
/// written in metres as the shortest decimals that read back exactly, so import gives back the
/// FK to ~1e-12 mm.
std::string urdf_from_model(const RobotModel& model);

/// Writes urdf_from_model(model) to path. Throws std::runtime_error when it cannot.
void save_urdf(const RobotModel& model, const std::string& path);

}  // namespace telearm
