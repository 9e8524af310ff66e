#include "telearm/input/serial_imu.hpp"

#include "telearm/input/imu_lines.hpp"
#include "telearm/link/serial_transport.hpp"

#include <fmt/format.h>

#include <array>
#include <stdexcept>

namespace telearm::input {

SerialImu::SerialImu(SerialImuOptions options) : options_(std::move(options)) {}

SerialImu::~SerialImu() { stop(); }

std::string SerialImu::describe() const {
  return fmt::format("serial IMU on {} @{} (MinIMU-9 AHRS \"!ANG:\" or \"Q w x y z\" lines)", options_.path, options_.baud);
}

void SerialImu::start(Sink& sink) {
  if (thread_.joinable()) throw std::logic_error("serial IMU on " + options_.path + ": already started");
  try {
    port_ = std::make_unique<link::SerialTransport>(options_.path, options_.baud);
  } catch (const link::TransportError& e) {
    throw std::runtime_error(std::string("serial IMU: ") + e.what());
  }
  {
    const std::lock_guard lock(mutex_);
    stopping_ = false;
    stats_.connected = true;
  }
  thread_ = std::thread([this, &sink] { run(sink); });
}

void SerialImu::stop() noexcept {
  {
    const std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
  if (port_) port_->close();
  port_.reset();
  const std::lock_guard lock(mutex_);
  stats_.connected = false;
}

DeviceStats SerialImu::stats() const {
  const std::lock_guard lock(mutex_);
  return stats_;
}

bool SerialImu::wait_for_stop(std::chrono::milliseconds d) {
  std::unique_lock lock(mutex_);
  return wake_.wait_for(lock, d, [this] { return stopping_; });
}

namespace {
// A pseudo-terminal's number goes to the next program that opens one: a lost pty is never
// reopened (it would read someone else's terminal). A serial adapter's path comes back when it
// is plugged in again.
bool is_pty(const std::string& path) { return path.rfind("/dev/pts/", 0) == 0; }
}  // namespace

void SerialImu::run(Sink& sink) {
  for (;;) {
    read_until_lost(sink);
    if (is_pty(options_.path)) {
      while (!wait_for_stop(options_.reopen_interval)) {
      }
      return;
    }
    // Lost (or stopping): reopen every reopen_interval until stop(); the wait is the sleep.
    while (!wait_for_stop(options_.reopen_interval)) {
      try {
        port_ = std::make_unique<link::SerialTransport>(options_.path, options_.baud);
      } catch (const link::TransportError&) {
        continue;  // still gone; the loss was reported once, retries are not errors
      }
      const std::lock_guard lock(mutex_);
      stats_.connected = true;
      break;
    }
    const std::lock_guard lock(mutex_);
    if (stopping_) return;
  }
}

void SerialImu::read_until_lost(Sink& sink) {
  std::array<std::uint8_t, 512> buffer{};
  std::string pending;            // the line so far, at most kMaxImuLineBytes + 1 kept
  std::size_t pending_bytes = 0;  // its whole length (an over-long line is read to its end)
  for (;;) {
    {
      const std::lock_guard lock(mutex_);
      if (stopping_) return;
    }
    std::size_t n = 0;
    try {
      n = port_->read_some(buffer, options_.read_poll);
    } catch (const link::TransportError& e) {
      const std::string text = fmt::format(
          "serial IMU on {}: expected orientation lines, got the port gone ({}); {}", options_.path, e.what(),
          is_pty(options_.path) ? std::string("a pty is not reopened (its number goes to the next program that opens one)")
                                : fmt::format("reopening every {} ms", options_.reopen_interval.count()));
      port_->close();
      {
        const std::lock_guard lock(mutex_);
        stats_.connected = false;
        ++stats_.errors;
        stats_.last_error = text;
      }
      sink.device_error(text);
      return;
    }
    for (std::size_t i = 0; i < n; ++i) {
      const char c = static_cast<char>(buffer[i]);
      if (c == '\n') {
        line(sink, pending, pending_bytes);
        pending.clear();
        pending_bytes = 0;
      } else {
        if (pending.size() <= kMaxImuLineBytes) pending += c;
        ++pending_bytes;
      }
    }
  }
}

void SerialImu::line(Sink& sink, std::string_view text, std::size_t bytes) {
  if (bytes > kMaxImuLineBytes) {
    bad_line(sink, fmt::format("IMU line too long: expected at most {} bytes, got {} in '{}'", kMaxImuLineBytes, bytes,
                               imu_excerpt(text)));
    return;
  }
  const ImuLineResult r = parse_imu_line(text);
  if (r.is_orientation()) {
    {
      const std::lock_guard lock(mutex_);
      ++stats_.samples;
    }
    OrientationSample s;
    s.q_ref_device = r.q_ref_device;
    s.deadman = true;  // no button on a serial IMU: the clutch is the station's
    s.sender_frame = r.ned ? SenderFrame::ned : SenderFrame::unknown;
    sink.orientation(s);
  } else if (r.is_error()) {
    bad_line(sink, "serial IMU on " + options_.path + ": " + r.error);
  }
}

void SerialImu::bad_line(Sink& sink, std::string text) {
  const auto now = std::chrono::steady_clock::now();
  std::string report;
  {
    const std::lock_guard lock(mutex_);
    ++stats_.errors;
    stats_.last_error = text;
    if (reported_any_ && now - last_report_ < options_.error_report_interval) {
      ++unreported_;
      return;
    }
    report = unreported_ > 0 ? fmt::format("{} ({} more bad lines since the last report)", text, unreported_) : std::move(text);
    reported_any_ = true;
    last_report_ = now;
    unreported_ = 0;
  }
  sink.device_error(report);
}

std::unique_ptr<InputDevice> make_serial_imu(const std::string& path, int baud) {
  if (path.empty()) throw std::invalid_argument("serial IMU: expected a serial device path (e.g. /dev/ttyUSB1), got an empty one");
  if (baud <= 0) throw std::invalid_argument(fmt::format("serial IMU on {}: expected a positive baud rate (e.g. 115200), got {}", path, baud));
  SerialImuOptions o;
  o.path = path;
  o.baud = static_cast<unsigned>(baud);
  return std::make_unique<SerialImu>(std::move(o));
}

}  // namespace telearm::input
