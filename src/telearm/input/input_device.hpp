// The input-source seam (issue 17; docs/input.md): every operator input device outside the
// browser — a leader arm (potentiometers on our leader firmware, or unpowered bus servos), a
// serial IMU — is an InputDevice. It reads its device on its own thread and hands each sample,
// already in physical units, to a Sink; the station's InputHub (input_hub.hpp) stamps it with the
// station's clock, keeps the latest per source, and the control loop maps the selected source's
// latest sample through the clutch and scaling (clutch.hpp) into the servo's typed input.
//
//   device thread:  read → decode → calibrate → sink.joints(...) / sink.orientation(...)
//   control thread: hub.latest(source) → clutch → motion::OperatorInput → TeleopServo
//
// A device never moves the arm by itself: the operator selects the source and engages it, the
// station refuses to follow a stale or disagreeing one (docs/input.md "Engage, follow, stale").
#pragma once

#include "telearm/kinematics/ik_analytic.hpp"  // kMaxDof

#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <string>
#include <string_view>

namespace telearm::input {

/// Joint angles of a leader arm, in its own joint order, already through its calibration: rad
/// for revolute joints (mm for prismatic), the same convention as the follower's model. The
/// leader's gripper (when it has one) is separate, as an opening 0 (closed) .. 1 (open).
struct JointSample {
  int count = 0;                             // leader joints in q (<= kMaxDof)
  std::array<double, kMaxDof> q{};           // rad (mm)
  bool has_gripper = false;
  double gripper_open = 0;                   // 0..1
  std::uint32_t device_seq = 0;              // the device's own sample counter, when it has one
};

/// The device's orientation in its reference frame (an IMU's world: east-north-up, or whatever
/// its firmware's fixed frame is), as a unit quaternion. `deadman` is the device's own enable
/// (a held button; true for devices without one).
/// The reference frame a device's format implies, when it implies one: the MinIMU-9 AHRS
/// firmware's "!ANG:" lines are NED (z down); a plain quaternion line says nothing.
enum class SenderFrame : std::uint8_t { unknown, zup, ned };

struct OrientationSample {
  Eigen::Quaterniond q_ref_device = Eigen::Quaterniond::Identity();
  bool deadman = true;
  SenderFrame sender_frame = SenderFrame::unknown;
};

/// Where a device's samples go. Called from the device's thread; must not block (the hub copies
/// the sample into a latest-value slot and returns).
class Sink {
 public:
  virtual ~Sink() = default;
  virtual void joints(const JointSample& s) noexcept = 0;
  virtual void orientation(const OrientationSample& s) noexcept = 0;
  /// The device could not read or decode (a bad line, a lost link, a servo that stopped
  /// answering): a message saying what was expected and what came. Samples may still follow.
  virtual void device_error(std::string_view what) noexcept = 0;
};

/// What a device says about itself (state `input.sources[]`, `telearm doctor`).
struct DeviceStats {
  std::uint64_t samples = 0;      // handed to the sink
  std::uint64_t errors = 0;       // bad lines / frames / reads
  std::string last_error;         // empty when none
  bool connected = false;         // the device is open and talking
};

class InputDevice {
 public:
  virtual ~InputDevice() = default;
  /// One line for logs and the welcome, e.g. "potentiometer leader on /dev/ttyACM1 (telearm-leader 0.1.0)".
  virtual std::string describe() const = 0;
  /// Opens the device and starts its reader thread, which calls `sink` until stop(). Throws
  /// std::runtime_error with a clear message when the device cannot be opened or does not
  /// answer as expected (the station does not start with a device it was told to use).
  virtual void start(Sink& sink) = 0;
  /// Stops the reader thread and closes the device. Idempotent; called before destruction.
  virtual void stop() noexcept = 0;
  virtual DeviceStats stats() const = 0;
};

}  // namespace telearm::input
