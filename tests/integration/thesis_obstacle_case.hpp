// The thesis's obstacle case as the integration tests drive it through `telearm script`: the
// 5-DOF arm with its default calibration, tool poses along the base's arc (q2..q4 = 40, 60, 40
// deg), the tool_pose fields of a pose, and the joints simavr's measured pulses stand for.
#pragma once

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/station/calibration.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <array>
#include <optional>
#include <string>

namespace telearm::testing {

struct ThesisObstacleCase {
  static constexpr double kDeg = M_PI / 180;
  RobotModel model = thesis_5dof_model();
  Calibration calibration = Calibration::thesis_default(model);
  /// The tool pose with the base at q1_deg on the case's arc.
  Eigen::Isometry3d pose(double q1_deg) const {
    const std::array<double, 5> q = {q1_deg * kDeg, 40 * kDeg, 60 * kDeg, 40 * kDeg, 0};
    return tool_pose(model, std::span<const double>(q.data(), q.size()));
  }
  /// `"position_mm":[..],"zyx_deg":[..]` of T, for a tool_pose line.
  static std::string pose_fields(const Eigen::Isometry3d& T) {
    const ZyxAngles a = zyx_from_rotation(T.linear());
    return fmt::format("\"position_mm\":[{:.6f},{:.6f},{:.6f}],\"zyx_deg\":[{:.6f},{:.6f},{:.6f}]", T.translation().x(), T.translation().y(),
                       T.translation().z(), a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg);
  }
  /// The joints (rad) of an avrsim log line {"event":"pulses","pulse_us":[...]} through the
  /// calibration; nothing for other lines and while a pin has no pulses (outputs off).
  std::optional<std::array<double, 5>> measured_q(const nlohmann::json& j) const {
    if (j.is_discarded() || j.value("event", "") != "pulses") return std::nullopt;
    std::array<double, 5> q{};
    for (int i = 0; i < 5; ++i) {
      const nlohmann::json& v = j["pulse_us"][static_cast<size_t>(i)];  // null while a pin has no pulses
      const double p = v.is_number() ? v.get<double>() : 0;
      if (!(p > 0)) return std::nullopt;
      q[static_cast<size_t>(i)] = calibration.joint_rad(i, calibration.servo_deg_from_pulse(p));
    }
    return q;
  }
};

}  // namespace telearm::testing
