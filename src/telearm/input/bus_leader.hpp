// bus_leader.hpp — an unpowered bus-servo arm (SO-101 on Feetech STS3215, or a Dynamixel arm)
// as a leader: the operator moves it by hand, its servos report where it is (docs/input-bus.md).
//
//   start(): PING every id (refusing, by name, the ones that do not answer), Torque_Enable = 0 on
//            every servo (a leader is moved by hand: a servo holding torque would fight the
//            operator), read each servo's Homing_Offset (to read in the calibration's frame
//            without writing EEPROM), then the reader thread:
//   thread:  one SYNC_READ of Present_Position a cycle (default 200 Hz) → ticks → rad (and the
//            gripper 0..1) through the calibration → sink.joints(). A servo missing from a reply
//            is a device_error naming it, and that cycle's sample is dropped: a sample is never
//            half of this cycle and half of the last.
//
// Calibration: LeRobot's leader calibration file (the format the follower's --calibration takes,
// src/telearm/station/lerobot_calibration.hpp), per motor {id, drive_mode, homing_offset,
// range_min, range_max}, ticks in the Present_Position frame of a servo holding homing_offset:
//   joint   q_rad   = dir * (ticks - mid) * 2π / 4095,   mid = (range_min + range_max) / 2,
//                                                         dir = drive_mode ? -1 : +1
//   gripper opening = clamp((ticks - range_min) / (range_max - range_min), 0, 1), 1 - that when
//                     drive_mode is 1
// (LeRobot's degrees are (ticks - mid) * 360 / 4095, and the follower's map is its inverse, so a
// leader and a follower with the same file agree). Without a file: q = (ticks - 2048) * 2π /
// 4096 and the gripper 0..1 over ticks 1365..2731 (the station's default jaw travel, servo 30 ..
// 150 deg about tick 2048: lerobot_calibration.cpp's export).
#pragma once

#include "telearm/bus/control_table.hpp"
// kMaxDof, which input_device.hpp uses but its robot_model.hpp include does not declare (on
// main at 4629b55): included first so this header compiles on its own.
#include "telearm/kinematics/ik_analytic.hpp"
#include "telearm/input/input_device.hpp"
#include "telearm/link/transport.hpp"

#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace telearm::input {

/// One motor of a LeRobot calibration file (ticks 0..4095 in the frame of a servo holding
/// homing_offset).
struct LeaderMotor {
  std::string name;
  int id = 0, drive_mode = 0, homing_offset = 0, range_min = 0, range_max = 0;
};

struct LeaderCalibration {
  std::string source;               // the file, for messages
  std::vector<LeaderMotor> motors;  // in id order
  [[nodiscard]] const LeaderMotor* find(int id) const;
};

/// Parses LeRobot's calibration JSON. Throws std::invalid_argument starting with `source` and
/// naming the motor and the field: not an object, missing or unknown fields, non-integers, id
/// out of 0..253 or used twice, drive_mode not 0/1, ticks out of 0..4095, range_min >= range_max.
/// (The same rules as the follower's parse_lerobot_calibration; written here so the input
/// devices do not link the whole Station.)
LeaderCalibration parse_leader_calibration(const nlohmann::json& doc, const std::string& source);
/// Reads and parses a file; a missing file or bad JSON is std::invalid_argument naming it.
LeaderCalibration load_leader_calibration(const std::string& path);

/// Ticks in the calibration's frame -> joint angle (rad), LeRobot's convention above.
double leader_joint_rad(const LeaderMotor& m, double ticks) noexcept;
/// Ticks -> gripper opening 0..1 (clamped), LeRobot's 0..100 % / 100.
double leader_gripper_open(const LeaderMotor& m, double ticks) noexcept;
/// Without a calibration: tick 2048 is 0 rad, 4096 ticks a turn (the servo's own frame).
double default_joint_rad(double ticks) noexcept;
double default_gripper_open(double ticks) noexcept;

struct BusLeaderOptions {
  bus::Protocol protocol = bus::Protocol::feetech;
  unsigned baud = 1'000'000;                      // SO-101's and Dynamixel X's usual rate (a pty ignores it)
  std::vector<std::uint8_t> ids{1, 2, 3, 4, 5, 6};
  int joints = 5;            // the first `joints` ids are the arm's joints, in order
  bool has_gripper = true;   // then the next id (the last) is the gripper
  std::optional<LeaderCalibration> calibration;  // empty: the default map above
  double rate_hz = 200;      // SYNC_READ cycles a second (100..1000: the station's follow needs >= 100)
  // Each servo's status packet is waited for this long, and a read retried this often, before
  // the servo counts as missing: a lost packet costs a retry, not the sample.
  std::chrono::milliseconds reply_timeout{10};
  int max_retries = 1;
  std::chrono::milliseconds start_timeout{2000};  // start() retries PING this long (servos powering up)
};

/// Throws std::invalid_argument naming what is wrong: ids empty, out of range or repeated, the
/// joint count not matching the ids, a rate out of 100..1000 Hz, an id the calibration has no
/// motor for, the calibration's "gripper" motor not being the gripper's id.
void validate(const BusLeaderOptions& options);

class BusLeader final : public InputDevice {
 public:
  /// `open` opens the bus (a serial path: link::serial_factory); `port` names it in messages.
  BusLeader(link::TransportFactory open, std::string port, BusLeaderOptions options);
  ~BusLeader() override;
  BusLeader(const BusLeader&) = delete;
  BusLeader& operator=(const BusLeader&) = delete;

  [[nodiscard]] std::string describe() const override;
  /// Throws std::runtime_error: the port cannot be opened, ids that do not answer PING (all of
  /// them, by id, with the ones that did), a model telearm has no control table for, servos of
  /// different register layouts, a Torque_Enable or Homing_Offset access that fails.
  void start(Sink& sink) override;
  void stop() noexcept override;
  [[nodiscard]] DeviceStats stats() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// A bus leader on the serial device `path` (a USB-serial adapter, or telearm-bussim's pty).
std::unique_ptr<InputDevice> make_bus_leader(const std::string& path, BusLeaderOptions options);

}  // namespace telearm::input
