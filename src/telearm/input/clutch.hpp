// Clutch and scaling (issue 17; docs/input.md): how a device's pose becomes the arm's target
// without a jump. Pure, allocation-free, for the control thread.
//
// The surgical-teleoperation convention: engaging the clutch takes the device's pose and the
// arm's commanded pose as a pair of references; while engaged the arm moves by the device's
// motion since then, times the motion scale; disengaged, the device moves freely (re-indexing:
// reposition the hand, engage again). A leader arm at scale 1 may instead be mirrored joint for
// joint (GELLO, LeRobot): it then engages only when leader and follower agree within a threshold,
// and the follower ramps onto the leader at a bounded speed before it follows.
#pragma once

#include "telearm/kinematics/ik_analytic.hpp"  // kMaxDof
#include "telearm/input/input_device.hpp"     // SenderFrame

#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <span>

namespace telearm::input {

/// How an orientation device's reference frame (the frame its quaternion maps device coordinates
/// into: v_ref = q · v_device) sits in the robot's base frame (docs/input-imu.md "Reference
/// frames"): R_base_ref = Rz(-heading) · R_preset, with R_preset taking the device's frame to a
/// z-up one and the heading aligning the operator's "forward" with the base's +x.
enum class FramePreset : std::uint8_t { zup, ned };
const char* to_string(FramePreset p) noexcept;  // "zup", "ned"
/// R_preset: zup is the identity (the phone's W3C frame: x east, y north, z up; a quaternion
/// sender in a z-up frame); ned is diag(1, -1, -1), a half turn about x (the MinIMU-9 AHRS
/// firmware's north-east-down: its clockwise yaw becomes counter-clockwise about up).
[[nodiscard]] Eigen::Matrix3d preset_rotation(FramePreset p) noexcept;

struct OrientationFrame {
  FramePreset preset = FramePreset::zup;
  // true: the heading is the device's own at the moment of engaging (its forward axis, in the
  // horizontal plane, becomes the base's +x), which removes the compass's or the power-on yaw;
  // false: the fixed `heading_rad` below.
  bool heading_at_engage = true;
  // true (--imu-frame auto, the IMU's default): the preset is what the device's format says at
  // engage (ned for the MinIMU-9 firmware's "!ANG:" lines), `preset` when it says nothing.
  bool preset_from_device = false;
  // Fixed heading: the yaw the device reports (in its frame's own sense: ned clockwise from
  // north seen from above, zup counter-clockwise from x) when its forward axis points along the
  // base's +x.
  double heading_rad = 0;
  // The device's axes that mean "forward" and "up" to the operator (device coordinates): the
  // heading is the forward axis's direction in the horizontal plane, or, when that axis is
  // within ~11 deg of vertical, the up axis's (leaning back when forward points up).
  Eigen::Vector3d forward_device = Eigen::Vector3d::UnitX();
  Eigen::Vector3d up_device = Eigen::Vector3d::UnitZ();

  /// The preset's usual device axes: ned the MinIMU-9 body (x forward, y right, z down), zup
  /// x forward, z up.
  [[nodiscard]] static OrientationFrame for_preset(FramePreset p) noexcept;
  /// The phone (W3C device frame: x to the screen's right, y to its top edge, z out of the
  /// screen): zup, forward = the top edge, up = out of the screen (held flat, screen up).
  [[nodiscard]] static OrientationFrame phone() noexcept;
};

/// The frame to use for a sample whose format implies `sender` (preset_from_device: that
/// preset, with the forward and up axes of for_preset; otherwise `f` unchanged).
[[nodiscard]] OrientationFrame resolve_frame(const OrientationFrame& f, SenderFrame sender) noexcept;

/// The heading (rad, counter-clockwise about the z-up frame's vertical, after R_preset) of the
/// device's forward direction for orientation `q_ref_device`.
[[nodiscard]] double forward_heading_rad(const OrientationFrame& f, const Eigen::Quaterniond& q_ref_device) noexcept;
/// R_base_ref for the frame, with the heading taken from `q_ref_device` when heading_at_engage.
[[nodiscard]] Eigen::Matrix3d base_from_reference(const OrientationFrame& f, const Eigen::Quaterniond& q_ref_device) noexcept;

/// Tilt-to-velocity (docs/input.md "The tilt mapping"): how far the device's up axis leaned since
/// engaging drives the tool's linear velocity, in the direction it leaned (tilt forward: +x, tilt
/// left: +y); a twist about the vertical does nothing.
struct TiltOptions {
  double dead_zone_rad = 5 * 3.14159265358979323846 / 180;  // below: no motion (a hand's tremor, the IMU's noise)
  double full_speed_rad = 30 * 3.14159265358979323846 / 180;  // at and beyond: the speed limit
  double base_speed_mm_s = 50;  // the speed limit at scale 1
};
/// The base-frame linear velocity (mm/s; z always 0) for a device rotation since engaging
/// `R_delta_base` (in base coordinates, applied on the left): the base's up axis turned by it
/// leans by angle a toward direction d (horizontal); speed = scale × base speed ×
/// clamp((a − dead zone) / (full − dead zone), 0, 1).
[[nodiscard]] Eigen::Vector3d tilt_velocity_mm_s(const Eigen::Matrix3d& R_delta_base, double scale, const TiltOptions& o = {}) noexcept;

/// What an orientation device drives: the tool's orientation (the clutch's target) or, by tilt,
/// its linear velocity.
enum class OrientationMapping : std::uint8_t { orientation, tilt };
const char* to_string(OrientationMapping m) noexcept;  // "orientation", "tilt"

/// An orientation device (IMU, phone) driving the tool's orientation.
class OrientationClutch {
 public:
  /// R_base_ref: the device's reference frame in the robot's base frame, fixed (identity: the
  /// device's frame is the base's, e.g. z up). Rotations are applied about the base's axes, so
  /// turning the device about its vertical turns the tool about the base's vertical.
  explicit OrientationClutch(const Eigen::Matrix3d& R_base_ref = Eigen::Matrix3d::Identity()) noexcept : R_base_ref_(R_base_ref) {}
  /// A frame whose R_base_ref is taken at every engage (base_from_reference).
  explicit OrientationClutch(const OrientationFrame& frame) noexcept : frame_(frame), use_frame_(true) {}
  /// Before engaging: the frame for the next engage (the station sets the selected source's).
  void set_frame(const OrientationFrame& frame) noexcept {
    frame_ = frame;
    use_frame_ = true;
  }

  void engage(const Eigen::Quaterniond& q_ref_device, const Eigen::Isometry3d& T_base_tool) noexcept;
  void disengage() noexcept { engaged_ = false; }
  [[nodiscard]] bool engaged() const noexcept { return engaged_; }
  [[nodiscard]] const Eigen::Matrix3d& R_base_ref() const noexcept { return R_base_ref_; }

  /// The tool target for the device's orientation now: the engage pose turned by the device's
  /// rotation since engaging (in the base frame), its angle times `scale`; the position stays.
  [[nodiscard]] Eigen::Isometry3d target(const Eigen::Quaterniond& q_ref_device, double scale) const noexcept;
  /// The device's rotation since engaging, rad (before scaling).
  [[nodiscard]] double angle_since_engage_rad(const Eigen::Quaterniond& q_ref_device) const noexcept;
  /// The device's rotation since engaging in base coordinates (R_base_ref · ΔR_ref · R_base_ref^T).
  [[nodiscard]] Eigen::Matrix3d rotation_since_engage_base(const Eigen::Quaterniond& q_ref_device) const noexcept;
  /// The tilt mapping's tool velocity now (tilt_velocity_mm_s of the rotation since engaging).
  [[nodiscard]] Eigen::Vector3d tilt_velocity_mm_s(const Eigen::Quaterniond& q_ref_device, double scale, const TiltOptions& o = {}) const noexcept {
    return input::tilt_velocity_mm_s(rotation_since_engage_base(q_ref_device), scale, o);
  }

 private:
  Eigen::Matrix3d R_base_ref_ = Eigen::Matrix3d::Identity();
  OrientationFrame frame_;
  bool use_frame_ = false;
  Eigen::Quaterniond q_ref_device0_ = Eigen::Quaterniond::Identity();
  Eigen::Isometry3d T_base_tool0_ = Eigen::Isometry3d::Identity();
  bool engaged_ = false;
};

enum class FollowStatus : std::uint8_t { disengaged, ramping, following };
const char* to_string(FollowStatus s) noexcept;

/// A leader arm's joints driving the follower's, index for index (leader joint i → follower
/// joint i, for the first min(leader, follower) joints).
class JointFollower {
 public:
  struct Options {
    double engage_threshold_rad = 0.5;    // absolute mapping: refuse to engage beyond this (GELLO: 0.5–0.8 rad)
    double ramp_speed_rad_s = 0.5;        // absolute mapping: the ramp onto the leader, per joint
    double ramp_done_rad = 0.5 * 3.14159265358979323846 / 180;  // within this of the leader on every joint: following
  };
  enum class Mapping : std::uint8_t { absolute, relative };

  JointFollower() noexcept : JointFollower(Options{}) {}
  explicit JointFollower(const Options& o) noexcept : o_(o) {}

  /// The largest |leader − follower| over the mapped joints and its joint index.
  struct Disagreement {
    double rad = 0;
    int joint = -1;
  };
  [[nodiscard]] static Disagreement disagreement(std::span<const double> leader, std::span<const double> follower) noexcept;

  /// Engages. Absolute: refused (returns false, disagreement in `why`) when they differ by more
  /// than the threshold on any joint; otherwise ramps from `follower`. Relative: always; the
  /// follower then moves by scale × the leader's motion since now.
  bool engage(Mapping mapping, std::span<const double> leader, std::span<const double> follower, Disagreement* why = nullptr) noexcept;
  void disengage() noexcept { status_ = FollowStatus::disengaged; }
  [[nodiscard]] FollowStatus status() const noexcept { return status_; }
  [[nodiscard]] Mapping mapping() const noexcept { return mapping_; }

  /// The follower's joint target this cycle (writes out[0..n) for n = the mapped count; the rest
  /// untouched); `scale` applies to the relative mapping only (absolute mirrors). Returns n.
  int target(std::span<const double> leader, double scale, double dt_s, std::span<double> out) noexcept;

 private:
  Options o_;
  Mapping mapping_ = Mapping::absolute;
  FollowStatus status_ = FollowStatus::disengaged;
  int n_ = 0;
  std::array<double, kMaxDof> leader0_{}, follower0_{}, ramp_{};
};

}  // namespace telearm::input
