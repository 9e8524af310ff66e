// One text line from a serial IMU, from raw bytes to an orientation (issue 17; docs/input-imu.md).
// A pure function: SerialImu, the unit and property tests, the simulator (tests/tools/imu_sim)
// and the fuzz target (tests/fuzz/fuzz_imu_line.cpp) all call these same functions, so what is
// tested is what runs.
//
// Two line formats:
//   "!ANG:roll,pitch,yaw"   the Pololu MinIMU-9 AHRS Arduino firmware (minimu-9-ahrs-arduino,
//                           Output.ino printdata() with PRINT_EULER): degrees, ZYX Euler angles
//                           of its DCM. With PRINT_ANALOGS / PRINT_DCM on it appends ",AN:..."
//                           and ",DCM:..." fields: everything after the third angle is ignored.
//   "Q w x y z" / "q,w,x,y,z"  a unit quaternion, w first, separated by whitespace or commas.
//
// The frame. The firmware's DCM maps body coordinates into earth coordinates (Matrix_update
// integrates DCM += DCM·[ω×] with ω the body rate), earth being north-east-down (x magnetic
// north, y east, z down: Drift_correction steers DCM's column 0 to the compass heading) and the
// body, with its default SENSOR_SIGN, x forward, y right, z down. Its Euler_angles() reads
//   pitch = -asin(DCM[2][0]), roll = atan2(DCM[2][1], DCM[2][2]), yaw = atan2(DCM[1][0], DCM[0][0]),
// i.e. DCM = Rz(yaw)·Ry(pitch)·Rx(roll) (positive pitch nose up, positive roll right side down,
// positive yaw clockwise seen from above). So the quaternion from an "!ANG:" line is
//   q_ref_device = AngleAxis(yaw, z)·AngleAxis(pitch, y)·AngleAxis(roll, x),
// rotating device (FRD) coordinates into the IMU's NED reference: v_ned = q · v_device.
// A "Q" line's quaternion is taken in the same sense (device → reference, Hamilton, Eigen's
// convention) in whatever reference frame the sender uses.
//
// Every other line (the firmware's banner "Pololu MinIMU-9 + Arduino AHRS", its six gyro/accel
// offset numbers at start-up, blank lines, other sensors' lines) is not an orientation line and
// is ignored. A line that starts like one of the two formats but does not finish as one is an
// error that says what was expected and what came.
#pragma once

#include <Eigen/Geometry>

#include <cstddef>
#include <string>
#include <string_view>

namespace telearm::input {

inline constexpr std::size_t kMaxImuLineBytes = 256;       // longer lines are refused (a stuck sender, not an IMU)
inline constexpr double kImuQuatNormTolerance = 0.05;     // a "Q" line's |q| must be within 1 ± this
inline constexpr double kImuAngleSlackDeg = 1e-3;          // rounding slack on the Euler ranges
inline constexpr std::size_t kImuExcerptBytes = 60;        // input quoted in an error at most this long

struct ImuLineResult {
  enum class Kind { orientation, ignored, error };
  Kind kind = Kind::ignored;
  Eigen::Quaterniond q_ref_device = Eigen::Quaterniond::Identity();  // unit; set when orientation
  bool ned = false;  // an "!ANG:" line: the MinIMU-9 AHRS firmware's NED frame (z down)
  std::string error;                                                 // set when error

  [[nodiscard]] bool is_orientation() const { return kind == Kind::orientation; }
  [[nodiscard]] bool is_error() const { return kind == Kind::error; }
  [[nodiscard]] bool is_ignored() const { return kind == Kind::ignored; }
};

/// Parses one line (without its '\n'; a trailing '\r', as Arduino's println sends, is dropped).
/// Never throws. Errors: over kMaxImuLineBytes, missing fields (or, on a "Q" line, extra ones), a field that is not
/// a decimal number, a non-finite number, an angle outside its range (roll and yaw [-180, 180],
/// pitch [-90, 90]), a quaternion whose norm is not within 1 ± kImuQuatNormTolerance.
ImuLineResult parse_imu_line(std::string_view line);

/// The firmware's Euler angles of `q` (degrees, the convention above), as an "!ANG:" line without
/// the newline: `decimals` after the point (the firmware's Serial.print(float) writes 2), or with
/// decimals < 0 enough digits to round-trip a double. The simulator and the tests write these.
std::string format_imu_ang_line(const Eigen::Quaterniond& q_ref_device, int decimals = -1);

/// A "Q w x y z" line (or "q,w,x,y,z" with `commas`), no newline; `decimals` as above.
std::string format_imu_quat_line(const Eigen::Quaterniond& q_ref_device, bool commas = false, int decimals = -1);

/// `text` quoted for an error message: printable ASCII as it is, any other byte as \xNN, cut to
/// at most `max_bytes` written with "... (N bytes)" after a cut.
std::string imu_excerpt(std::string_view text, std::size_t max_bytes = kImuExcerptBytes);

}  // namespace telearm::input
