// A serial IMU (`--imu serial:/dev/ttyUSB1`; docs/input-imu.md): orientation text lines on a
// serial port — the Pololu MinIMU-9 AHRS firmware's "!ANG:roll,pitch,yaw" or a plain
// "Q w x y z" line (imu_lines.hpp has both formats and the frame) — read on the device's own
// thread and handed to the sink, one OrientationSample a good line.
//
// A serial IMU has no button, so every sample has deadman = true: the operator's enable is the
// station's clutch. A bad line is counted and reported through device_error, at most once every
// `error_report_interval` (a sender stuck printing garbage at 50 Hz must not flood the log; the
// count and last_error in stats() hold every one). When the port goes away (end of file, a
// hang-up, a read error: a USB adapter unplugged, the simulator gone) the device reports it once,
// shows connected = false, and tries to reopen the path every `reopen_interval` — it sleeps
// between attempts, never spins.
#pragma once

#include "telearm/input/input_device.hpp"

#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

namespace telearm::link {
class Transport;
}

namespace telearm::input {

inline constexpr unsigned kDefaultImuBaud = 115200;  // the MinIMU-9 AHRS firmware's Serial.begin

struct SerialImuOptions {
  std::string path;                                    // /dev/ttyUSB1, /dev/ttyACM0, a pty
  unsigned baud = kDefaultImuBaud;                     // ignored by a pty
  std::chrono::milliseconds error_report_interval{1000};
  std::chrono::milliseconds reopen_interval{1000};
  std::chrono::milliseconds read_poll{100};            // how soon stop() is noticed
};

class SerialImu final : public InputDevice {
 public:
  explicit SerialImu(SerialImuOptions options);
  ~SerialImu() override;
  SerialImu(const SerialImu&) = delete;
  SerialImu& operator=(const SerialImu&) = delete;

  std::string describe() const override;
  /// Opens the port (std::runtime_error naming the path and the OS reason when it cannot) and
  /// starts the reader. Throws std::logic_error when already started.
  void start(Sink& sink) override;
  void stop() noexcept override;
  DeviceStats stats() const override;

 private:
  void run(Sink& sink);
  void read_until_lost(Sink& sink);
  void line(Sink& sink, std::string_view text, std::size_t bytes);
  void bad_line(Sink& sink, std::string text);
  bool wait_for_stop(std::chrono::milliseconds d);  // true when stop() came first

  SerialImuOptions options_;
  std::unique_ptr<link::Transport> port_;  // the reader thread's, once started
  std::thread thread_;

  mutable std::mutex mutex_;  // guards the fields below
  std::condition_variable wake_;
  bool stopping_ = false;
  DeviceStats stats_;
  std::chrono::steady_clock::time_point last_report_{};
  bool reported_any_ = false;
  std::uint64_t unreported_ = 0;  // bad lines since the last device_error text
};

/// `--imu serial:PATH[@BAUD]`'s device. Throws std::invalid_argument for an empty path or a baud
/// rate that is not positive.
std::unique_ptr<InputDevice> make_serial_imu(const std::string& path, int baud = static_cast<int>(kDefaultImuBaud));

}  // namespace telearm::input
