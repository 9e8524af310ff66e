// sim_device.cpp — Controller<RealTimeHal> in a thread behind a socketpair; see sim_device.hpp.
#include "telearm/station/sim_device.hpp"

#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <stdexcept>
#include <thread>

#include "firmware/core/controller.hpp"
#include "telearm/link/fd_transport.hpp"

namespace telearm::station {
// Named, not anonymous: SimDevice::Impl (external linkage) holds these types.
namespace sim_device_detail {

namespace proto = telearm::protocol;

// The HAL contract (firmware/core/hal.hpp) in wall-clock time: millis/micros from steady_clock,
// the UART is the device end of the socketpair (non-blocking both ways), servo_write stores the
// pulse, the EEPROM is a 1 KB array (erased, so the firmware boots on its defaults).
class RealTimeHal {
 public:
  explicit RealTimeHal(int fd) : fd_(fd), t0_(std::chrono::steady_clock::now()) { eeprom_.fill(0xFF); }

  uint32_t millis() const {
    return static_cast<uint32_t>(
        std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0_).count());
  }
  uint16_t micros16() const {
    return static_cast<uint16_t>(
        std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - t0_).count());
  }
  bool uart_read(uint8_t& byte) {
    if (rx_pos_ == rx_len_) {
      const ssize_t n = ::recv(fd_, rx_.data(), rx_.size(), MSG_DONTWAIT);
      if (n <= 0) return false;
      rx_len_ = static_cast<std::size_t>(n);
      rx_pos_ = 0;
    }
    byte = rx_[rx_pos_++];
    return true;
  }
  // All or nothing into a TX buffer the loop flushes, like the AVR's interrupt-driven ring.
  bool uart_write(const uint8_t* data, uint8_t length) {
    if (tx_len_ + length > tx_.size()) return false;
    std::memcpy(tx_.data() + tx_len_, data, length);
    tx_len_ += length;
    return true;
  }
  uint16_t uart_take_overruns() { return 0; }
  uint16_t uart_take_framing_errors() { return 0; }
  void servo_write(uint8_t channel, uint16_t pulse_us) { pulse_us_.at(channel) = pulse_us; }
  void servo_enable(bool on) { outputs_on_ = on; }
  void eeprom_read(uint16_t address, uint8_t* data, uint8_t length) const {
    for (uint8_t i = 0; i < length; ++i) data[i] = eeprom_.at(static_cast<std::size_t>(address) + i);
  }
  void eeprom_write(uint16_t address, const uint8_t* data, uint8_t length) {
    for (uint8_t i = 0; i < length; ++i) eeprom_.at(static_cast<std::size_t>(address) + i) = data[i];
  }
  void watchdog_kick() {}
  bool reset_was_watchdog() const { return false; }

  // Loop side: pushes buffered TX bytes into the socket as far as it takes them.
  void flush() {
    std::size_t done = 0;
    while (done < tx_len_) {
      const ssize_t n = ::send(fd_, tx_.data() + done, tx_len_ - done, MSG_DONTWAIT | MSG_NOSIGNAL);
      if (n <= 0) break;  // host not reading (or gone): keep the rest, the controller drops what no longer fits
      done += static_cast<std::size_t>(n);
    }
    std::memmove(tx_.data(), tx_.data() + done, tx_len_ - done);
    tx_len_ -= done;
  }
  [[nodiscard]] bool rx_buffered() const { return rx_pos_ != rx_len_; }

 private:
  int fd_;
  std::chrono::steady_clock::time_point t0_;
  std::array<uint8_t, 256> rx_{};
  std::size_t rx_len_ = 0, rx_pos_ = 0;
  std::array<uint8_t, 512> tx_{};  // a few frames: telemetry is 20 Hz, replies are one per request
  std::size_t tx_len_ = 0;
  std::array<uint16_t, proto::kServoCount> pulse_us_{};
  bool outputs_on_ = false;
  std::array<uint8_t, 1024> eeprom_{};  // ATmega328P
};

}  // namespace sim_device_detail

using sim_device_detail::RealTimeHal;

struct SimDevice::Impl {
  int host_fd = -1, dev_fd = -1;
  std::unique_ptr<RealTimeHal> hal;
  std::unique_ptr<fw::Controller<RealTimeHal>> fw;
  std::atomic<bool> stop{false};
  std::thread loop;

  void run() {
    fw->boot();
    while (!stop.load(std::memory_order_relaxed)) {
      fw->step();
      hal->flush();
      if (!hal->rx_buffered()) {
        // Idle: sleep until a byte comes or 1 ms passes (motion and the watchdog run per ms).
        pollfd pfd{dev_fd, POLLIN, 0};
        ::poll(&pfd, 1, 1);
      }
    }
  }
};

SimDevice::SimDevice() : impl_(std::make_unique<Impl>()) {
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0)
    throw std::runtime_error(std::string("sim: socketpair: ") + std::strerror(errno));
  impl_->host_fd = sv[0];
  impl_->dev_fd = sv[1];
  impl_->hal = std::make_unique<RealTimeHal>(impl_->dev_fd);
  impl_->fw = std::make_unique<fw::Controller<RealTimeHal>>(*impl_->hal);
  impl_->loop = std::thread([this] { impl_->run(); });
}

SimDevice::~SimDevice() {
  impl_->stop = true;
  impl_->loop.join();
  ::close(impl_->dev_fd);
  ::close(impl_->host_fd);
}

std::unique_ptr<link::Transport> SimDevice::open_host() {
  // A dup per connection: a Session that drops its transport closes only its own descriptor, and
  // the device end stays up, as a board stays powered while its cable is replugged.
  const int fd = ::dup(impl_->host_fd);
  if (fd < 0) throw link::TransportError(std::string("sim: dup: ") + std::strerror(errno));
  return std::make_unique<link::FdTransport>(fd, "socketpair to the in-process firmware core");
}

}  // namespace telearm::station
