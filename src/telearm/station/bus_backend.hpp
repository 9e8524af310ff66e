// bus_backend.hpp — `feetech:DEV`, `dynamixel:DEV` and `bussim`: a RobotBackend over a chain of
// serial-bus servos (Feetech STS3215, Dynamixel X series) driven straight from the PC through
// bus::BusClient (src/telearm/bus/bus_client.hpp). Reference: docs/bus-servos.md, "Backends".
//
// Units. The backend contract speaks pulses in µs because the Station's calibration turns joint
// angles into a servo angle servo_deg (0..180) and that into pulse_us = pulse_min_us +
// (pulse_max_us - pulse_min_us) * servo_deg / 180. A bus servo has no pulse: this backend undoes
// that map and sends the servo angle as encoder ticks,
//   tick = center_tick + dir * (servo_deg - 90) * ticks_per_turn / 360,
// so servo_deg 90 (the calibration's q = 0 by default) is center_tick, and the 0..180 range is
// half a turn around it. Present positions come back the same way (ticks -> servo_deg -> µs).
// center_tick and dir are per channel (BusBackendOptions); tick values are in the servo's own
// Present_Position frame as the operator reads it before telearm touches the servo.
//
// The 0/4095 seam. A single-turn servo only knows positions 0..4095 and moves inside them, so a
// joint whose half turn around center_tick crosses the seam would go the long way. At connect
// the backend then shifts the servo's Homing_Offset (an EEPROM write, lock handled) so that the
// travel sits in the middle of the servo's range, and adds the shift back on every read and
// write; reads are also unwrapped against the previous one, so a joint reads continuously.
//
// Threads. One bus thread owns the BusClient and the port: each control cycle it sends one
// SYNC_WRITE of the latest goals (while armed) and one SYNC_READ of the present positions, plus
// one lower-rate SYNC_READ (load, voltage, temperature, hardware errors) every few cycles.
// send_pulses() only stores the latest targets (never blocks, never allocates); commands are
// handed to the bus thread and waited for, bounded. estop() latches host side at once (no target
// goes out after it returns or while it waits), then has torque switched off.
//
// Faults. A corrupt, late or missing status packet is counted and retried within
// BusClientOptions::max_retries; it never ends the loop. A servo that has not answered for
// `stale_after` puts the device in link_lost (latched: new goals stop, the servos hold the last
// ones), which only reset() leaves once every servo answers again; nothing ever re-arms by itself.
// A lost port (TransportError) is reopened; the servos are checked again and left disarmed.
#pragma once

#include <array>
#include <cmath>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "telearm/bus/control_table.hpp"
#include "telearm/link/transport.hpp"
#include "telearm/station/robot_backend.hpp"

namespace telearm::station {

/// Per channel: where the servo's ticks sit relative to the calibration's servo angle.
struct TickMap {
  double center_tick = 2048;  // the tick at servo_deg 90
  int dir = 1;                // +1: ticks grow with servo_deg; -1: the servo is mounted reversed
  double ticks_per_turn = 4096;
  double pulse_min_us = 544, pulse_max_us = 2400;  // the calibration's pulse range (servo 0 and 180 deg)

  [[nodiscard]] double servo_deg_from_us(double us) const noexcept;
  [[nodiscard]] double us_from_servo_deg(double deg) const noexcept;
  [[nodiscard]] double ticks_from_us(double us) const noexcept;  // continuous (not wrapped)
  [[nodiscard]] double us_from_ticks(double ticks) const noexcept;
  /// Does the travel (servo_deg 0..180 around center_tick) cross a multiple of ticks_per_turn?
  [[nodiscard]] bool travel_crosses_seam() const noexcept;
};

/// The representative of `raw` (a single-turn reading, 0..ticks_per_turn-1) nearest to
/// `reference`: a reading that wrapped past the seam continues where the last one left off.
[[nodiscard]] double unwrap_ticks(double raw, double reference, double ticks_per_turn) noexcept;

struct BusBackendOptions {
  bus::Protocol protocol = bus::Protocol::feetech;
  std::string model;                  // empty: sts3215 (feetech), xl430-w250 (dynamixel); also xl330 / xl430 / xm430
  std::vector<std::uint8_t> ids;      // channel i -> ids[i]; empty: 1..6 (at most kBackendChannels)
  std::array<double, kBackendChannels> center_tick{2048, 2048, 2048, 2048, 2048, 2048};
  std::array<int, kBackendChannels> dir{1, 1, 1, 1, 1, 1};
  // Per channel, from the calibration's bus fields (calibration.hpp BusServoCalibration): the
  // Homing_Offset whose Present_Position frame center_tick and the range are given in (0: the raw
  // frame), and the allowed travel in ticks (NaN: servo 0..180 deg, the pulse range). Goals are
  // clamped to the travel, and the seam check at connect uses it.
  std::array<double, kBackendChannels> frame_homing_offset{0, 0, 0, 0, 0, 0};
  std::array<double, kBackendChannels> min_tick{NAN, NAN, NAN, NAN, NAN, NAN};
  std::array<double, kBackendChannels> max_tick{NAN, NAN, NAN, NAN, NAN, NAN};
  double pulse_min_us = 544, pulse_max_us = 2400;  // the calibration's pulse range (and the clamp)
  double max_speed_deg_per_s = 90;    // written to the servos (Feetech Goal_Velocity, Dynamixel Profile_Velocity)
  int feetech_acceleration = 50;      // STS Acceleration register (its own units; LeRobot writes 254 = none)
  int dynamixel_profile_acceleration = 50;  // Profile_Acceleration (214.577 rev/min² units)
  double cycle_hz = 100;              // bus control cycles per second
  int slow_read_every = 10;           // one load/voltage/temperature/error read every N cycles
  std::chrono::milliseconds reply_timeout{20};  // BusClient's default: room for a loaded host
  int max_retries = 2;
  std::chrono::milliseconds stale_after{500};  // a servo silent this long: link_lost
};

/// Where the bytes go: a fresh transport per (re)connection, and what describe() says.
struct BusPort {
  link::TransportFactory open;
  std::string description;            // "feetech /dev/ttyUSB0 @1000000"
  std::shared_ptr<void> keep_alive;   // the emulator process behind a `bussim` port
};

/// The bus backend's options from BackendOptions (ids 1..bus_channels unless given; the
/// per-channel tick map; robot_backend.cpp). Throws BackendError for more values than channels.
BusBackendOptions bus_backend_options(bus::Protocol protocol, const BackendOptions& options);

std::unique_ptr<RobotBackend> make_bus_backend(BusPort port, BusBackendOptions options);

/// `feetech:DEV` / `dynamixel:DEV` over a serial device at `baud`.
std::unique_ptr<RobotBackend> make_bus_serial_backend(const std::string& device, unsigned baud, BusBackendOptions options);

/// `bussim`: starts telearm-bussim (next to `self_exe`, or $TELEARM_BUSSIM) with the options'
/// protocol, model and ids plus `extra_args` (fault injection, e.g. {"--drop", "0.05"}), and
/// drives its pty. The process is started by connect().
std::unique_ptr<RobotBackend> make_bussim_backend(const std::string& self_exe, std::vector<std::string> extra_args,
                                                  BusBackendOptions options);

}  // namespace telearm::station
