// Robot backends: the one interface the Station drives every arm through, whatever carries the
// bytes — `sim` (the firmware's own control logic running in-process), `avrsim` (the real
// firmware ELF in simavr behind a pty), `serial:DEV` (a real board), `legacy:DEV` (an unmodified
// thesis controller, docs/thesis.md §4), `feetech:DEV` / `dynamixel:DEV` (serial-bus servos
// driven from the PC) and `bussim` (those servos emulated by telearm-bussim; bus_backend.hpp).
// One contract test suite (tests/unit/station/robot_backend_contract)
// runs against every backend that can run here.
//
// Threading: send_pulses() is for the Station's control thread — it never blocks and never
// allocates: it stores the latest targets and a sender thread inside the backend forwards them
// (latest-value: a slow link skips intermediate targets, nothing queues). status() is cheap and
// thread-safe (a mutex and a copy of plain data). Everything else blocks for a bounded time and
// is called from the Station's command thread, never from the control thread.
//
// Safety: no backend ever arms by itself, also not after a reconnection; arm() is the only way
// to motion. estop() goes out ahead of any queued targets.
#pragma once

#include "telearm/link/link_stats.hpp"

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <limits>
#include <memory>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace telearm::station {

constexpr int kBackendChannels = 6;  // firmware servo channels (the thesis arm: 5 joints + gripper)

/// The device's own state as it last reported it (or, for `legacy`, as the host assumes it).
enum class DeviceStatus : std::uint8_t {
  disconnected,  // no handshake yet, or the link is down and reconnecting
  disarmed,      // connected, holding (or outputs off after boot); targets are refused
  armed,         // following targets under the device's own rate limit
  link_lost,     // the device's watchdog fired: holding; only arm() moves it again
  estop,         // outputs off, latched until reset()
  incompatible,  // handshake found another protocol version: nothing will be sent
};
const char* to_string(DeviceStatus s) noexcept;

struct BackendCapabilities {
  bool telemetry = true;   // current_us are measured by the device (legacy: assumed)
  bool estop = true;       // a device-side latched e-stop exists (legacy: none, host stops sending)
  bool disarm = true;
};

/// A bus servo's fault bits in ServoHealth::fault_bits: the Feetech error byte's layout, onto
/// which Dynamixel's Hardware_Error_Status is mapped (docs/bus-servos.md, "Backends").
namespace servo_fault {
inline constexpr std::uint8_t voltage = 0x01;      // input voltage out of range
inline constexpr std::uint8_t angle = 0x02;        // angle sensor / encoder
inline constexpr std::uint8_t overheat = 0x04;
inline constexpr std::uint8_t overcurrent = 0x08;  // Feetech "overele", Dynamixel electrical shock
inline constexpr std::uint8_t overload = 0x20;
inline constexpr std::uint8_t alert = 0x80;        // Dynamixel alert whose cause was not read (yet)
}  // namespace servo_fault
/// "voltage", "angle", "overheat", "overcurrent", "overload", "alert" for bit 0..7 of
/// servo_fault; "bitN" for the bits without a name.
const char* servo_fault_name(int bit) noexcept;

/// One bus servo as the bus backends last saw it (feetech, dynamixel, bussim); id 0 on every
/// channel of the other backends, and on channels without a servo.
struct ServoHealth {
  std::uint8_t id = 0;
  std::uint8_t fault_bits = 0;  // servo_fault bits of its latest status packet
  bool stale = false;           // silent for longer than the backend's staleness limit
  double silent_s = 0;          // since its last good position reply
  std::uint64_t replies_ok = 0;  // position reads it answered
  std::uint64_t missed = 0;      // position reads given up on after the retries
  double load_percent = 0, voltage_v = 0, temperature_c = 0;  // from the lower-rate reads
};

/// Plain data, copied out under a mutex: no strings, no allocation.
struct BackendStatus {
  DeviceStatus device = DeviceStatus::disconnected;
  bool outputs_on = false;
  std::array<double, kBackendChannels> commanded_us{};  // the device's target after its clamping
  std::array<double, kBackendChannels> current_us{};    // the pulse it is emitting (or holding)
  double telemetry_age_s = std::numeric_limits<double>::infinity();
  std::uint64_t generation = 0;  // +1 per (re)connection
  std::uint64_t targets_sent = 0, targets_skipped = 0;  // latest-value: skipped = overwritten before sending
  std::uint64_t targets_refused = 0;  // NACKed or timed out
  std::uint8_t last_clamp_mask = 0;   // bit i: the device clamped channel i's last target
  // The last targets the device acknowledged and when the ACK came (steady clock; epoch when
  // none yet, or for backends without ACKs): what bench/ measures input-to-frame latency on.
  std::array<std::uint16_t, kBackendChannels> acked_us{};
  std::chrono::steady_clock::time_point acked_at{};
  link::LinkStats link;               // RTT, retransmits, CRC errors (zeros where not applicable)
  // Bus backends: per channel; bit i of the masks is channel i (fault bits set / stale).
  std::array<ServoHealth, kBackendChannels> servos{};
  std::uint8_t servo_fault_mask = 0, servo_stale_mask = 0;
};

/// The target counters of BackendStatus as every backend keeps them: bumped lock-free from
/// send_pulses (the control thread) and the backend's sender thread, read by status().
struct TargetCounters {
  std::atomic<std::uint64_t> sent{0}, skipped{0}, refused{0};
  void copy_to(BackendStatus& s) const noexcept {
    s.targets_sent = sent.load();
    s.targets_skipped = skipped.load();
    s.targets_refused = refused.load();
  }
};

/// The outcome of a blocking command.
struct BackendResult {
  bool ok = false;
  std::string message;  // on failure: what was refused and why (device state, timeout, link down)
};

class BackendError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Fault injection for the contract tests (tests/unit/station/robot_backend_contract.cpp) and an
/// operator "reconnect"; backends without a reconnecting link return nullptr from test_hooks().
class BackendTestHooks {
 public:
  virtual ~BackendTestHooks() = default;
  /// Drops the link as if the device had vanished; the backend reconnects by itself (disarmed).
  virtual void drop_link() = 0;
  /// While stalled, every host -> device write is silently discarded (targets, heartbeats):
  /// the device's watchdog sees silence, the host still receives telemetry.
  virtual void stall_link(bool stalled) = 0;
};

class RobotBackend {
 public:
  virtual ~RobotBackend() = default;

  /// "sim (firmware core in-process)", "avrsim /dev/pts/7 (telearm_fw.elf)", "serial /dev/ttyACM0".
  [[nodiscard]] virtual std::string describe() const = 0;
  [[nodiscard]] virtual BackendCapabilities capabilities() const = 0;

  /// Opens and handshakes, bounded by `timeout`. Throws BackendError with the reason.
  virtual void connect(std::chrono::milliseconds timeout) = 0;

  /// Control thread: latest-value target pulses (µs) for all channels. Never blocks or allocates.
  /// Ignored (counted as skipped) while the device is not armed.
  virtual void send_pulses(std::span<const double, kBackendChannels> pulses_us) noexcept = 0;

  /// Command thread, each bounded (≤ ~2 s).
  virtual BackendResult arm() = 0;
  virtual BackendResult disarm() = 0;
  virtual BackendResult estop() = 0;
  virtual BackendResult reset() = 0;  // leaves estop / link_lost for disarmed, never armed

  [[nodiscard]] virtual BackendStatus status() const = 0;
  /// Why the link is not up (empty when it is). Allocates: not for the control thread.
  [[nodiscard]] virtual std::string last_error() const = 0;
  /// Firmware name and version as the device reported it ("telearm-fw 1.0.0"), empty if unknown.
  [[nodiscard]] virtual std::string firmware() const = 0;

  /// Fault injection (see BackendTestHooks); nullptr when the backend has none.
  virtual BackendTestHooks* test_hooks() noexcept { return nullptr; }
};

struct BackendOptions {
  std::string self_exe;             // argv[0]'s resolved path, to find telearm-avrsim and the ELF
  std::string avrsim_log_path;      // avrsim: where the simulator's JSON lines go (empty: dropped)
  double avrsim_report_hz = 0;      // avrsim: measured-pulse report rate (0: none)
  unsigned serial_baud = 115200;
  // Bus servos (feetech:DEV, dynamixel:DEV, bussim; bus_backend.hpp, docs/bus-servos.md).
  unsigned bus_baud = 1'000'000;
  std::string bus_model;               // empty: sts3215 (feetech), xl430-w250 (dynamixel)
  std::vector<std::uint8_t> bus_ids;   // channel i -> bus_ids[i]; empty: 1..bus_channels
  int bus_channels = kBackendChannels;  // servos when no ids are given (the calibration's channels)
  std::vector<double> bus_center_ticks;  // per channel: the tick at servo 90 deg (default 2048)
  std::vector<int> bus_dirs;             // per channel: +1, or -1 for a reversed servo
  std::vector<double> bus_homing_offsets;  // per channel: the Homing_Offset frame the ticks are in (default 0: raw)
  std::vector<double> bus_min_ticks, bus_max_ticks;  // per channel: allowed travel (NaN or absent: servo 0..180 deg)
  double pulse_min_us = 544, pulse_max_us = 2400;  // the calibration's pulse range: what a bus backend's µs mean
  std::vector<std::string> bussim_args;  // bussim: extra telearm-bussim arguments (fault injection)
};

/// "sim" | "avrsim" | "serial:DEV" | "legacy:DEV" | "feetech:DEV" | "dynamixel:DEV" | "bussim" |
/// "bussim:dynamixel". Throws BackendError naming the accepted forms for anything else. Does not
/// connect.
///
/// What the µs mean for a bus backend (no pulse on the wire): the calibration's servo angle,
/// servo_deg = 180 * (µs - pulse_min_us) / (pulse_max_us - pulse_min_us), sent as encoder ticks
/// center_tick + dir * (servo_deg - 90) * 4096 / 360 (bus_backend.hpp).
std::unique_ptr<RobotBackend> make_backend(const std::string& spec, const BackendOptions& options);

/// One factory per form (what make_backend calls after parsing the spec). None connects.
std::unique_ptr<RobotBackend> make_sim_backend();
std::unique_ptr<RobotBackend> make_avrsim_backend(const BackendOptions& options);
std::unique_ptr<RobotBackend> make_serial_backend(const std::string& device, unsigned baud);
std::unique_ptr<RobotBackend> make_legacy_backend(const std::string& device);

}  // namespace telearm::station
