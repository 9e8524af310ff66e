// The station's input sources (issue 17; docs/input.md): the browser (its jog, twist, target
// and pose messages, as before), the phone's orientation (input_sample messages from the page),
// and the devices `telearm run` was given (a leader arm, a serial IMU: input/input_device.hpp).
// The hub is every device's Sink: it stamps each sample with the station's clock and keeps the
// latest per source in a seqlock, so the control loop reads it wait-free; writers (a device's
// thread, the command threads for the phone) take a per-source mutex among themselves only.
#pragma once

#include "telearm/input/input_device.hpp"
#include "telearm/station/seqlock.hpp"

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>

namespace telearm::station {

enum class InputSource : std::uint8_t { browser, leader, imu, phone };
inline constexpr int kInputSources = 4;
const char* to_string(InputSource s) noexcept;  // "browser", ...
std::optional<InputSource> input_source_from(std::string_view name) noexcept;

/// The newest sample of one source (plain data: the seqlock copies it).
struct SourceSample {
  double t_s = -1;             // station time it arrived; < 0: none yet
  std::uint64_t count = 0;     // samples so far
  bool joints = false;         // which of the two below is set
  input::JointSample q;        // leader arms
  std::array<double, 4> wxyz{1, 0, 0, 0};  // orientation devices: unit quaternion
  bool deadman = true;
  input::SenderFrame sender_frame = input::SenderFrame::unknown;  // orientation devices: what their format says
  // Samples refused as jumps (see InputHub::publish), and the newest one's size: the station
  // lets go of a source whose count changes while it follows it.
  std::uint64_t jumps = 0;
  int jump_joint = -1;     // the leader's joint; -1 for an orientation
  double jump_rad = 0;     // how far it jumped
  double jump_dt_s = 0;    // since the last sample taken
  // Device errors: the device's own (a timeout, a lost link) and the samples refused.
  std::uint64_t errors = 0;
  std::array<char, 160> last_error{};  // NUL-terminated, cut to fit
};

/// The fastest a hand moves a leader joint or turns an IMU or a phone, rad/s. A sample that
/// moves faster than this since the last one taken (with the interval floored at
/// kJumpMinIntervalS, for samples that arrive together) is a jump: a pot's wiper losing
/// contact, a misread servo, an AHRS re-aligning its heading. It is refused, not followed.
inline constexpr double kMaxJointSpeedRadS = 15.0;
inline constexpr double kMaxTurnSpeedRadS = 20.0;
inline constexpr double kJumpMinIntervalS = 0.01;

class InputHub {
 public:
  /// `clock_s`: the station's clock (seconds), called from the devices' threads.
  explicit InputHub(std::function<double()> clock_s);
  ~InputHub();
  InputHub(const InputHub&) = delete;
  InputHub& operator=(const InputHub&) = delete;

  /// Before start(): the device behind `source` (leader or imu).
  void add_device(InputSource source, std::unique_ptr<input::InputDevice> device);
  /// The browser and the phone always are; a device source when it was given.
  [[nodiscard]] bool available(InputSource source) const noexcept;
  /// Starts every device (throws what its start() throws, naming the source).
  void start();
  void stop() noexcept;

  /// Any thread: a sample of `source`, stamped now. Refused, as a device error saying why: a
  /// joint count outside 0..kMaxDof, an angle or gripper opening that is not finite or a
  /// quaternion that is not (or has no length), and a jump (faster than kMaxJointSpeedRadS /
  /// kMaxTurnSpeedRadS since the last sample taken: counted in SourceSample::jumps, the newest
  /// sample stays the last one taken, so a stream that keeps jumping goes stale).
  void publish(InputSource source, const input::JointSample& s) noexcept;
  void publish(InputSource source, const input::OrientationSample& s) noexcept;
  /// The control loop: the newest sample of `source` (wait-free).
  [[nodiscard]] SourceSample latest(InputSource source) const noexcept { return slots_[index(source)].value.load(); }

  /// For the state and the welcome (allocates: not from the control loop).
  struct Info {
    std::string describe;    // the device's own line; "" for the browser and the phone
    input::DeviceStats stats;
    std::uint64_t device_errors = 0;
    std::string last_device_error;
  };
  [[nodiscard]] Info info(InputSource source) const;

 private:
  static std::size_t index(InputSource s) noexcept { return static_cast<std::size_t>(s); }
  class DeviceSink;
  void refuse(InputSource source, std::string_view what) noexcept;  // a device error
  struct Slot {
    std::mutex writer_mu;  // among writers only; the reader never takes it
    Seqlock<SourceSample> value;
    SourceSample last;     // guarded by writer_mu
  };
  std::function<double()> clock_s_;
  std::array<Slot, kInputSources> slots_;
  std::array<std::unique_ptr<input::InputDevice>, kInputSources> devices_;
  std::array<std::unique_ptr<DeviceSink>, kInputSources> sinks_;
  bool started_ = false;
};

}  // namespace telearm::station
