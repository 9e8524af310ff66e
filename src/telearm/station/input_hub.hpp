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
};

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

  /// Any thread: a sample of `source`, stamped now.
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
  struct Slot {
    std::mutex writer_mu;  // among writers only; the reader never takes it
    Seqlock<SourceSample> value;
    SourceSample last;     // guarded by writer_mu
    mutable std::mutex info_mu;
    std::uint64_t errors = 0;  // guarded by info_mu
    std::string last_error;    // guarded by info_mu
  };
  std::function<double()> clock_s_;
  std::array<Slot, kInputSources> slots_;
  std::array<std::unique_ptr<input::InputDevice>, kInputSources> devices_;
  std::array<std::unique_ptr<DeviceSink>, kInputSources> sinks_;
  bool started_ = false;
};

}  // namespace telearm::station
