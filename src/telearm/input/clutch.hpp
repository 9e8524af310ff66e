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

#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <span>

namespace telearm::input {

/// An orientation device (IMU, phone) driving the tool's orientation.
class OrientationClutch {
 public:
  /// R_base_ref: the device's reference frame in the robot's base frame (identity: the device's
  /// frame is the base's, e.g. z up). Rotations are applied about the base's axes, so turning the
  /// device about its vertical turns the tool about the base's vertical.
  explicit OrientationClutch(const Eigen::Matrix3d& R_base_ref = Eigen::Matrix3d::Identity()) noexcept : R_base_ref_(R_base_ref) {}

  void engage(const Eigen::Quaterniond& q_ref_device, const Eigen::Isometry3d& T_base_tool) noexcept;
  void disengage() noexcept { engaged_ = false; }
  [[nodiscard]] bool engaged() const noexcept { return engaged_; }

  /// The tool target for the device's orientation now: the engage pose turned by the device's
  /// rotation since engaging (in the base frame), its angle times `scale`; the position stays.
  [[nodiscard]] Eigen::Isometry3d target(const Eigen::Quaterniond& q_ref_device, double scale) const noexcept;
  /// The device's rotation since engaging, rad (before scaling).
  [[nodiscard]] double angle_since_engage_rad(const Eigen::Quaterniond& q_ref_device) const noexcept;

 private:
  Eigen::Matrix3d R_base_ref_;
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
