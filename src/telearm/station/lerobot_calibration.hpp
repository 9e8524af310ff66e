// LeRobot calibration files in and out (docs/bus-servos.md "LeRobot calibrations").
//
// A LeRobot calibration is one JSON object per motor name:
//   {"shoulder_pan": {"id": 1, "drive_mode": 0, "homing_offset": -1234, "range_min": 800, "range_max": 3300}, ...}
// with ticks (4096 a turn) in the servo's Present_Position frame while it holds homing_offset.
// LeRobot reads an arm joint in degrees as (present - mid) * 360 / 4095, mid = (range_min +
// range_max) / 2, and the gripper as 0..100 % of its range.
//
// Import: each motor goes to the model's joint of the same name (the gripper motor, named
// "gripper" or like the model's jaw joint, to the gripper); motors whose names match no joint go
// to the joints left over in id order (said in the notes). Joint i gets servo channel i, the
// gripper channel dof, and
//   servo_deg = 90 + (4095 / 4096) * q_deg,   bus {id, center_tick = mid, drive_mode, range, homing_offset}
// so that the bus backend's tick = mid + dir * q_deg * 4095 / 360 is LeRobot's own map, and the
// range becomes the joint's limits: q in +-(range_max - range_min) / 2 * 360 / 4095 deg.
#pragma once

#include "telearm/model/robot_model.hpp"
#include "telearm/station/calibration.hpp"
#include "telearm/station/robot_backend.hpp"

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace telearm {

/// Servo degrees per joint degree that makes telearm's tick map LeRobot's (4095 ticks per 360 deg
/// in LeRobot's degrees, 4096 in the bus backend's).
inline constexpr double kLerobotScale = 4095.0 / 4096.0;

struct LerobotMotor {
  std::string name;
  int id = 0, drive_mode = 0, homing_offset = 0, range_min = 0, range_max = 0;
};

/// The shape test used by --calibration: a non-empty object without "telearm_calibration" whose
/// members are all objects holding at least one of LeRobot's five fields.
bool is_lerobot_calibration(const nlohmann::json& doc) noexcept;

/// Parses and checks a LeRobot file (in id order). Throws std::invalid_argument naming the
/// motor and the field: not an object, missing or unknown fields, non-integers, id out of
/// 0..253 or used twice, drive_mode not 0/1, ticks out of 0..4095, range_min >= range_max.
std::vector<LerobotMotor> parse_lerobot_calibration(const nlohmann::json& doc, const std::string& source);

struct LerobotImport {
  Calibration calibration;
  std::vector<std::string> notes;  // how the names were matched, what was not driven
};

/// Throws std::invalid_argument naming every motor it cannot map and every arm joint left
/// without a motor.
LerobotImport import_lerobot_calibration(const nlohmann::json& doc, const RobotModel& model, const std::string& source);

struct LerobotExport {
  nlohmann::json doc;
  std::vector<std::string> notes;  // what LeRobot's format cannot say (scale != 1, narrowed ranges)
};

/// A calibration as LeRobot's file. A joint imported from LeRobot and unchanged gives back its
/// five values; any other joint (a calibration made in telearm, or an offset recorded since) is
/// derived from its map: mid is the tick at q = 0, moved to 2048 through homing_offset (Feetech's
/// Present = Actual - Homing_Offset), the range the largest symmetric one inside the joint's
/// limits, drive_mode 1 when ticks fall as q grows. Virtual joints are left out.
LerobotExport export_lerobot_calibration(const Calibration& calibration, const RobotModel& model);

/// The bus backend's map from the calibration (BackendOptions' bus_channels, ids, centre ticks,
/// directions, homing offsets and tick ranges), when it has bus fields; channels without them
/// keep the defaults (id channel + 1, centre 2048, dir +1, servo 0..180 deg). The command line's
/// --bus-* flags are applied over this (apps/telearm/station_commands.cpp).
void bus_map_into(const Calibration& calibration, station::BackendOptions& options);

}  // namespace telearm
