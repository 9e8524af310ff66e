// The potentiometer leader arm (issue 17; docs/input-pot-leader.md): six potentiometers on an
// ATmega328P's A0..A5 running our leader firmware (firmware/, telearm_fw_leader), which streams
// their 10-bit ADC counts as protocol v1 LEADER_SAMPLE frames at 200 Hz. PotLeader is the
// InputDevice that talks to it: IDENTIFY handshake (anything but "telearm-leader" is refused),
// HEARTBEAT to keep it streaming, LEADER_SAMPLE through a PotLeaderCalibration into
// JointSample (rad). PotLeaderSim runs the same firmware in telearm-avrsim with its ADC pins
// driven from an --adc-pty, so tests (and `telearm run --leader avrsim`) move a simulated leader.
#pragma once

#include <sys/types.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

// kMaxDof lives here; input_device.hpp expects it from robot_model.hpp, which does not declare it.
#include "telearm/kinematics/ik_analytic.hpp"
#include "telearm/input/input_device.hpp"
#include "telearm/link/protocol/protocol.hpp"
#include "telearm/link/transport.hpp"

namespace telearm::link {
class SimulatedArm;
}

namespace telearm::input {

inline constexpr int kPotChannels = protocol::kLeaderChannelCount;  // A0..A5
inline constexpr double kPotMaxCounts = protocol::kLeaderAdcMaxCounts;  // 10-bit ADC: 0..1023

/// One potentiometer as a joint: q_rad = (counts - zero_counts) * rad_per_count. The sign of
/// rad_per_count is the direction. Default: a 270° pot centred (1023 counts span 270°).
struct PotJointCalibration {
  double zero_counts = 511.5;
  double rad_per_count = 270.0 * 3.14159265358979323846 / 180.0 / 1023.0;  // 0.0046064 rad
};

/// The pot that works the gripper: opening 0 at closed_counts, 1 at open_counts (linear,
/// clamped to 0..1; open_counts may be below closed_counts).
struct PotGripperCalibration {
  int channel = 5;
  double closed_counts = 0;
  double open_counts = 1023;
};

/// Joint i reads ADC channel i; the gripper, when there is one, a channel of its own.
/// Default (default_pot_leader_calibration()): joints on A0..A4, each a centred 270° pot,
/// gripper on A5 over its full travel.
struct PotLeaderCalibration {
  std::vector<PotJointCalibration> joints;
  std::optional<PotGripperCalibration> gripper;

  /// Throws std::invalid_argument saying which field is wrong, what was expected and what came.
  void validate() const;
  /// Counts (one per channel, 0..1023) to a sample; device_seq is the device's counter.
  [[nodiscard]] JointSample to_sample(std::span<const std::uint16_t> counts, std::uint32_t device_seq) const;
  /// The inverse, for simulators: the (fractional) counts per channel that give these joint
  /// angles and gripper opening (channels without a role get 511.5). Throws std::out_of_range
  /// when an angle needs counts outside 0..1023 (beyond the pot's travel).
  [[nodiscard]] std::array<double, kPotChannels> counts_for(std::span<const double> q_rad,
                                                            std::optional<double> gripper_open = {}) const;
};

PotLeaderCalibration default_pot_leader_calibration();
/// `{"joints":[{"zero_counts":512,"rad_per_count":0.0046}, ...], "gripper":{"channel":5,
/// "closed_counts":300,"open_counts":700}}` ("gripper" optional). `source` names it in errors.
/// Throws std::invalid_argument: not JSON, unknown or missing keys, wrong types, bad values.
PotLeaderCalibration parse_pot_leader_calibration(std::string_view json_text, std::string_view source = "calibration");
/// Reads and parses a file; throws std::invalid_argument naming the file.
PotLeaderCalibration load_pot_leader_calibration(const std::string& path);

struct PotLeaderOptions {
  unsigned baud = 115200;
  std::chrono::milliseconds handshake_timeout{3000};  // IDENTIFY_REPLY within this
  std::chrono::milliseconds identify_retry{250};       // IDENTIFY resent this often meanwhile
  std::chrono::milliseconds heartbeat_period{100};     // well inside the firmware's 250 ms watchdog
  std::chrono::milliseconds silence_timeout{500};      // no LEADER_SAMPLE this long: device_error
  // A lost link (the board unplugged, its simulator gone): the port is opened again this often,
  // and the handshake repeated (only a telearm leader is taken), until stop().
  bool reopen = true;
  std::chrono::milliseconds reopen_interval{500};
  std::string reopen_reason;  // said when reopen is false
};

class PotLeader final : public InputDevice {
 public:
  /// `open` opens the link (serial_factory, simulated_arm_factory); `where` names it in
  /// messages ("/dev/ttyACM1").
  PotLeader(link::TransportFactory open, std::string where, PotLeaderCalibration calibration,
            PotLeaderOptions options = {});
  ~PotLeader() override;
  PotLeader(const PotLeader&) = delete;
  PotLeader& operator=(const PotLeader&) = delete;

  [[nodiscard]] std::string describe() const override;
  void start(Sink& sink) override;
  void stop() noexcept override;
  [[nodiscard]] DeviceStats stats() const override;
  /// Samples the device's counter says were sent but never arrived (lost or corrupted).
  [[nodiscard]] std::uint64_t lost_samples() const;
  [[nodiscard]] const PotLeaderCalibration& calibration() const { return calibration_; }

 private:
  void run();
  void connect();  // opens and handshakes; throws std::runtime_error saying why not
  bool reconnect(const std::string& why);  // false: stopped, or not to be reopened
  void handle_frame(const protocol::Frame& f);
  void account_parser();
  void report(const std::string& what);

  link::TransportFactory open_;
  std::string where_;
  PotLeaderCalibration calibration_;
  PotLeaderOptions options_;
  std::unique_ptr<link::Transport> transport_;  // replaced under mu_, used by the reader thread
  Sink* sink_ = nullptr;
  std::string identity_;  // "telearm-leader 0.1.0", after the handshake; guarded by mu_
  std::thread reader_;
  std::atomic<bool> stop_{false};
  std::uint8_t tx_seq_ = 0;
  protocol::FrameParser parser_;
  std::uint64_t parser_errors_reported_ = 0;
  mutable std::mutex mu_;
  DeviceStats stats_;
  std::uint64_t lost_ = 0;
  std::optional<std::uint16_t> last_seq_;
  std::chrono::steady_clock::time_point last_sample_time_{};
  bool silent_reported_ = false;
};

/// Opens a leader on a serial port (or a pty) at 115200 baud.
std::unique_ptr<InputDevice> make_pot_leader(const std::string& path, PotLeaderCalibration calibration);

/// The leader firmware ELF for a program at `self_exe`: $TELEARM_LEADER_FIRMWARE_ELF, then the
/// build-tree layout next to the program, then this build tree's own path. Empty when none exists.
std::string find_leader_firmware_elf(const std::string& self_exe);

struct PotLeaderSimOptions {
  std::string avrsim_exe;   // empty: link::find_avrsim_exe(self_exe)
  std::string leader_elf;   // empty: find_leader_firmware_elf(self_exe)
  std::string self_exe = "/proc/self/exe";
  double speed = 1.0;       // simulated seconds per wall second
  std::string log_path;     // the simulator's stdout lines, when set
  std::vector<std::string> extra_args;
  std::chrono::milliseconds reply_timeout{3000};  // for each "adc" line's "ok"
};

/// telearm-avrsim running the leader firmware, with an --adc-pty to set the pots.
class PotLeaderSim {
 public:
  /// Throws std::runtime_error when the simulator or the ELF is missing or does not start.
  explicit PotLeaderSim(PotLeaderCalibration calibration, PotLeaderSimOptions options = {});
  ~PotLeaderSim();
  PotLeaderSim(const PotLeaderSim&) = delete;
  PotLeaderSim& operator=(const PotLeaderSim&) = delete;

  /// The leader's serial pty (open it through transport_factory(), not by path).
  [[nodiscard]] const std::string& pty() const;
  [[nodiscard]] pid_t pid() const;
  /// Its --adc-pty: lines "adc CH MILLIVOLTS" move the simulated pots (answered "ok" or "error: ...").
  [[nodiscard]] const std::string& adc_pty() const noexcept { return adc_link_; }
  [[nodiscard]] link::TransportFactory transport_factory() const;
  /// A PotLeader on this simulator with the same calibration.
  [[nodiscard]] std::unique_ptr<PotLeader> make_device(PotLeaderOptions options = {}) const;

  /// Moves the simulated pots so the calibration reads these angles (and gripper opening);
  /// returns the integer counts set per channel. Throws as counts_for(), or std::runtime_error
  /// when the simulator does not confirm.
  std::array<int, kPotChannels> set_angles(std::span<const double> q_rad, std::optional<double> gripper_open = {});
  /// Sets each channel to exactly these counts (0..1023).
  void set_counts(std::span<const int> counts);
  /// One raw "adc CH MV" line; throws with the simulator's "error: ..." reply.
  void set_millivolts(int channel, int millivolts);

  /// The millivolts simavr converts to exactly `counts` (it computes mV * 1023 / 5000, floored).
  static int millivolts_for_counts(int counts);

 private:
  void command(const std::string& line);
  PotLeaderCalibration calibration_;
  PotLeaderSimOptions options_;
  std::string dir_;       // temporary directory holding the adc pty link
  std::string adc_link_;
  std::shared_ptr<link::SimulatedArm> sim_;
  int adc_fd_ = -1;
};

}  // namespace telearm::input
