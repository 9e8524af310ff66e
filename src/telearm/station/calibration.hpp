// Calibration: the per-joint affine map between joint space (the kinematic model's q, rad) and
// servo space (the servo's command angle, degrees 0..180, and its pulse in µs) — the thesis's
// "DH3" matrix written as one line per joint — plus the procedures that find it on a real arm.
//
//   servo_deg = offset_servo_deg + sign * scale * q_deg          (per joint with a servo)
//   pulse_us  = pulse_min_us + (pulse_max_us - pulse_min_us) * servo_deg / 180
#pragma once

#include "telearm/model/robot_model.hpp"

#include <nlohmann/json.hpp>

#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

namespace telearm {

/// A bus servo's map (optional, per joint and for the gripper; docs/bus-servos.md "LeRobot
/// calibrations"): which servo, and where its ticks sit. Ticks are in the Present_Position frame
/// of a servo holding `homing_offset` (LeRobot's frame; the bus backend converts them to the raw
/// frame for the protocol: Feetech Present = Actual - Offset, Dynamixel Present = Actual + Offset).
///   tick = center_tick + dir * (servo_deg - 90) * 4096 / 360,   dir = drive_mode ? -1 : +1
/// The bus backend clamps goals to range_min_tick..range_max_tick (the servo's allowed travel),
/// and the command line's --bus-ids / --bus-centers / --bus-dirs override these.
struct BusServoCalibration {
  int id = 1;                  // bus id, 0..253
  double center_tick = 2048;   // the tick at servo_deg 90
  int drive_mode = 0;          // 0, or 1: reversed (ticks fall as servo_deg grows)
  int range_min_tick = 0, range_max_tick = 4095;  // allowed travel, 0 <= min < max <= 4095
  int homing_offset = 0;       // the Homing_Offset the ticks are read with (kept for an export)
  std::string motor;           // the LeRobot motor name it came from (empty: the joint's name)

  [[nodiscard]] int dir() const noexcept { return drive_mode == 1 ? -1 : 1; }
  /// servo_deg at a tick (the inverse of the map above).
  [[nodiscard]] double servo_deg_at(double tick) const noexcept { return 90.0 + dir() * (tick - center_tick) * 360.0 / 4096.0; }
  nlohmann::json to_json() const;
  static BusServoCalibration from_json(const nlohmann::json& j, const std::string& where);
};

struct JointCalibration {
  int servo_channel = -1;          // firmware channel 0..5, or -1 for a virtual joint (held at 0)
  double sign = 1;                 // +1 or -1: does the servo turn the joint's positive way?
  double scale = 1;                // servo degrees per joint degree (> 0)
  double offset_servo_deg = 90;    // servo angle at q = 0
  double servo_min_deg = 0, servo_max_deg = 180;  // the servo's usable range
  std::optional<BusServoCalibration> bus;          // a bus servo's id and tick map, when known
};

struct Calibration {
  std::string model;                       // the model it was made for
  std::vector<JointCalibration> joints;    // one per actuated joint, in model order
  double pulse_min_us = 544, pulse_max_us = 2400;  // servo 0 and 180 degrees (Arduino Servo map)
  int gripper_channel = 5;                 // -1 when the arm has none
  std::optional<BusServoCalibration> gripper_bus;  // the gripper's bus servo (its range: closed .. open)

  /// The thesis prototype's default (docs/thesis.md §2), for thesis-6dof or thesis-5dof. Assumptions, as
  /// the thesis gives no per-joint map: unit scale; offsets from the vertical configuration
  /// (servo {80, 80, 38, 105, 68} <-> q = (0, 90, 0, [0], 90, 0) deg); signs +1; q4 virtual. A
  /// wrong sign shows up in `detect_reversed_joint` and is fixed in the calibration file.
  static Calibration thesis_default(const RobotModel& model);

  /// The calibration to use when none is given: thesis_default for the models named
  /// thesis-6dof / thesis-5dof (built in, or a URDF of that robot), otherwise a generic map
  /// for any chain: joint i -> servo channel i, sign +1, scale 1, offset 90 (q = 0 is servo 90
  /// deg), servo range 0..180 (so q in [-90, 90] deg; a prismatic joint's mm count as deg
  /// here: give it a calibration file), gripper on channel dof, or -1 when all six channels are
  /// joints. Throws std::invalid_argument naming the model when it has more than six joints
  /// (more than the firmware's channels) or a home outside [-90, 90] deg (the Station narrows
  /// the model's limits to the servo ranges, and home must stay inside them).
  static Calibration default_for(const RobotModel& model);

  /// Throws std::invalid_argument when the calibration does not fit the model (joint count,
  /// channels out of 0..5 or used twice, non-finite numbers, sign not +-1, scale <= 0,
  /// min > max, pulse range not increasing; bus fields: id out of 0..253 or used twice,
  /// drive_mode not 0/1, ticks out of 0..4095 or min >= max, bus fields on a virtual joint).
  void validate(const RobotModel& model) const;

  double servo_deg(int joint, double q_rad) const noexcept;
  double joint_rad(int joint, double servo_deg) const noexcept;
  double pulse_us(double servo_deg) const noexcept;
  double servo_deg_from_pulse(double pulse_us) const noexcept;
  /// The joint range the servo can reach, in rad (min <= max whatever the sign).
  void joint_range_rad(int joint, double& lo, double& hi) const noexcept;

  /// Joint vector -> six servo pulses (channels without a joint keep `idle_pulse_us`, e.g. the
  /// gripper's own command). Returns false (pulses untouched) when a joint's servo angle falls
  /// outside its servo range.
  bool pulses_from_joints(std::span<const double> q_rad, std::span<double, 6> pulses_us, double gripper_pulse_us) const noexcept;

  /// Calibration step: the operator jogged joint `joint` until the arm sits at the reference
  /// angle q_ref_rad (e.g. the vertical pose); the servo was then at `servo_deg`. Sets the
  /// offset so that the map reproduces that pair.
  void record_offset(int joint, double q_ref_rad, double servo_deg_at_ref);

  /// Does any joint or the gripper carry bus fields?
  [[nodiscard]] bool has_bus_map() const noexcept;
  /// The gripper's servo angles (closed, open) from gripper_bus: 0 % and 100 % of its range as
  /// LeRobot reads them (range_min closed, range_max open; reversed with drive_mode 1).
  [[nodiscard]] std::optional<std::pair<double, double>> gripper_servo_deg() const noexcept;

  nlohmann::json to_json() const;
  static Calibration from_json(const nlohmann::json& doc, const std::string& source = "calibration");
};

/// A reversed joint: for a series of commanded joint steps and the steps the arm was measured
/// to make (same joint, any units proportional to each other), true when they mostly disagree
/// in sign — the calibration's sign for that joint is wrong. Needs at least 3 steps larger than
/// `min_step` in magnitude; returns nullopt when there is not enough motion to tell.
std::optional<bool> detect_reversed_joint(std::span<const double> commanded_steps, std::span<const double> measured_steps,
                                          double min_step);

/// One observation of the calibration procedure: the operator jogged `joint` until the arm sat
/// at a reference angle they can check (a jig, the vertical pose, a square against the base);
/// the servo was then at `servo_deg`.
struct CalibrationReference {
  int joint = 0;
  double q_ref_rad = 0;
  double servo_deg = 0;
};

/// What the references of one joint say after the latest one.
struct JointCalibrationFit {
  int joint = 0;
  int references = 0;       // kept for this joint
  bool slope_fitted = false;  // sign and scale come from the references (>= 2, spanning >= 10 deg)
  bool reversed = false;    // the fitted sign differs from the one the procedure started with
  double sign = 1, scale = 1, offset_servo_deg = 90;
  double residual_deg = 0;  // worst servo-angle misfit of a reference (0 for one or two)
};

/// The calibration procedure (CLI `telearm calibrate`, the UI's calibration panel, the
/// `calibration_record` message): a calibration changed joint by joint from reference poses.
///  - One reference of a joint fixes its offset; sign and scale stay.
///  - Two or more, spanning at least 10 deg of joint angle, fix sign, scale and offset together:
///    a least-squares line servo_deg = offset + k * q_deg. A negative k where the calibration
///    had sign +1 (or the reverse) is a reversed joint — the measurement (where the operator
///    put the arm) disagrees with the command (where the calibration said the servo puts it) —
///    and the sign flips; the fit reports it.
/// A reference that would make the map unusable (|k| outside [0.2, 5] servo deg per joint deg, or
/// a misfit over 5 deg against the others: a mistyped angle) is refused with the numbers and not
/// kept, so nothing recorded before is lost.
class CalibrationProcedure {
 public:
  explicit CalibrationProcedure(Calibration start);
  /// Throws std::invalid_argument for a joint out of range, a virtual joint (no servo), non-finite
  /// values, a servo angle outside 0..180 (or the joint's wider servo range) or a reference the
  /// fit refuses (see above).
  JointCalibrationFit record(int joint, double q_ref_rad, double servo_deg);
  /// Forget a joint's references and return it to the starting calibration.
  void clear(int joint);
  [[nodiscard]] const Calibration& calibration() const noexcept { return current_; }
  [[nodiscard]] const Calibration& start() const noexcept { return start_; }
  [[nodiscard]] const std::vector<CalibrationReference>& references() const noexcept { return refs_; }
  [[nodiscard]] bool changed() const noexcept { return !refs_.empty(); }
  /// {"calibration": ..., "references": [{"joint","ref_deg","servo_deg"}], "fits": [...]} for the UI.
  [[nodiscard]] nlohmann::json to_json() const;

 private:
  JointCalibrationFit fit(int joint, const std::vector<CalibrationReference>& refs, JointCalibration& out) const;
  Calibration start_, current_;
  std::vector<CalibrationReference> refs_;
};

nlohmann::json to_json(const JointCalibrationFit& f);

/// Writes the calibration file (Calibration::to_json, indented) atomically: a temporary file in
/// the same directory, flushed, then renamed over `path`; an existing file is first copied to
/// `path.bak`. Throws std::runtime_error naming the path when it cannot write.
void save_calibration(const Calibration& c, const std::string& path);

}  // namespace telearm
