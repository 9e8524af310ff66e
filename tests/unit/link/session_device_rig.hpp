// session_device_rig.hpp — the real firmware core (firmware/core on firmware/hal/host) running in
// a thread on the far end of a socketpair, in wall-clock time, so Session unit tests talk to the
// same state machine, watchdog and rate limiter that run on the ATmega328P. Hooks let a test
// rewrite device replies (e.g. claim another protocol version), drop or record host writes, mute
// the device or hang up its end.
#pragma once

#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <functional>
#include <mutex>
#include <span>
#include <thread>
#include <vector>

#include "firmware/core/controller.hpp"
#include "firmware/hal/host/host_hal.hpp"
#include "telearm/link/fd_transport.hpp"
#include "telearm/link/protocol/protocol.hpp"

namespace telearm::testing {

namespace proto = telearm::protocol;

class FirmwareOnSocket {
 public:
  // Rewrites one complete device frame in place (bytes from SOF to CRC) before it is sent.
  using ReplyFilter = std::function<void(std::vector<std::uint8_t>& frame)>;

  explicit FirmwareOnSocket(ReplyFilter filter = {}) : filter_(std::move(filter)) {
    int sv[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0) throw std::runtime_error("socketpair");
    host_fd_ = sv[0];
    dev_fd_ = sv[1];
    fw_.boot();
    thread_ = std::thread([this] { run(); });
  }
  ~FirmwareOnSocket() {
    stop_ = true;
    thread_.join();
    ::close(dev_fd_);
    ::close(host_fd_);
  }

  // Each call gives the session a new descriptor on the same link (reconnect tests).
  link::TransportFactory factory() {
    return [this]() -> std::unique_ptr<link::Transport> {
      if (unplugged_) throw link::TransportError("rig: device unplugged");
      return std::make_unique<link::FdTransport>(::dup(host_fd_), "socketpair to firmware core");
    };
  }

  // Observers of the device, read under the device's lock.
  template <class F>
  auto with_device(F f) {
    std::lock_guard lock(mu_);
    return f(fw_, hal_);
  }
  proto::DeviceState state() { return with_device([](auto& fw, auto&) { return fw.state(); }); }

  // The device end goes away as a dying simulator's pty master does: the host reads end of file
  // at once, and no further open succeeds (unplugged_).
  void hang_up() {
    unplugged_ = true;
    ::shutdown(dev_fd_, SHUT_RDWR);
  }
  // The device stops reading: host writes fail with EPIPE, while its replies may still come.
  void stop_reading() { ::shutdown(dev_fd_, SHUT_RD); }
  // The device stops processing and answering (a SIGSTOPped simulator): bytes still go into the
  // socket buffer, nothing comes back.
  std::atomic<bool> mute_{false};

  std::atomic<bool> unplugged_{false};

 private:
  void run() {
    using namespace std::chrono;
    const auto t0 = steady_clock::now();
    while (!stop_) {
      if (mute_) {
        std::this_thread::sleep_for(microseconds(500));
        continue;
      }
      std::uint8_t buf[256];
      const ssize_t n = ::recv(dev_fd_, buf, sizeof buf, MSG_DONTWAIT);
      std::vector<std::uint8_t> tx;
      {
        std::lock_guard lock(mu_);
        hal_.now_ms = static_cast<std::uint32_t>(duration_cast<milliseconds>(steady_clock::now() - t0).count());
        if (n > 0) hal_.push_rx(std::vector<std::uint8_t>(buf, buf + n));
        do fw_.step(); while (!hal_.rx.empty());
        tx.swap(hal_.tx);
      }
      if (!tx.empty()) {
        if (filter_) tx = filtered(tx);
        std::size_t done = 0;
        while (done < tx.size()) {
          const ssize_t w = ::send(dev_fd_, tx.data() + done, tx.size() - done, MSG_NOSIGNAL);
          if (w <= 0) break;
          done += static_cast<std::size_t>(w);
        }
      }
      std::this_thread::sleep_for(microseconds(500));
    }
  }

  // The device writes whole frames per uart_write, so split the batch by its LEN fields.
  std::vector<std::uint8_t> filtered(const std::vector<std::uint8_t>& tx) {
    std::vector<std::uint8_t> out;
    std::size_t i = 0;
    while (i + proto::kFrameOverhead <= tx.size() && tx[i] == proto::kStartByte) {
      const std::size_t len = proto::kFrameOverhead + tx[i + 1];
      std::vector<std::uint8_t> frame(tx.begin() + static_cast<long>(i), tx.begin() + static_cast<long>(i + len));
      filter_(frame);
      out.insert(out.end(), frame.begin(), frame.end());
      i += len;
    }
    out.insert(out.end(), tx.begin() + static_cast<long>(i), tx.end());
    return out;
  }

  ReplyFilter filter_;
  int host_fd_ = -1, dev_fd_ = -1;
  std::mutex mu_;
  fw::HostHal hal_;
  fw::Controller<fw::HostHal> fw_{hal_};
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// Recomputes the CRC of a frame whose bytes a filter changed.
inline void refresh_crc(std::vector<std::uint8_t>& frame) { proto::write_frame_crc(frame.data()); }

// A transport wrapper that drops the frames (whole writes) a predicate selects.
class DroppingTransport : public link::Transport {
 public:
  using Predicate = std::function<bool(std::span<const std::uint8_t> frame)>;
  DroppingTransport(std::unique_ptr<link::Transport> inner, Predicate drop) : inner_(std::move(inner)), drop_(std::move(drop)) {}
  void write(std::span<const std::uint8_t> bytes) override {
    if (drop_(bytes)) {
      ++dropped;
      return;
    }
    inner_->write(bytes);
  }
  std::size_t read_some(std::span<std::uint8_t> b, std::chrono::milliseconds t) override { return inner_->read_some(b, t); }
  void close() override { inner_->close(); }
  [[nodiscard]] std::string describe() const override { return "dropping(" + inner_->describe() + ")"; }
  inline static std::atomic<int> dropped{0};

 private:
  std::unique_ptr<link::Transport> inner_;
  Predicate drop_;
};

// Every frame the host wrote (a write is one frame: the session writes whole frames), in order.
struct WireLog {
  struct Entry {
    proto::MsgType type;
    std::uint8_t seq;
    std::chrono::steady_clock::time_point at;
  };
  std::mutex mu;
  std::vector<Entry> frames;
  std::vector<Entry> snapshot() {
    std::lock_guard lock(mu);
    return frames;
  }
  int count(proto::MsgType type) {
    int n = 0;
    for (const auto& e : snapshot()) n += e.type == type;
    return n;
  }
};

class RecordingTransport : public link::Transport {
 public:
  RecordingTransport(std::unique_ptr<link::Transport> inner, WireLog& log) : inner_(std::move(inner)), log_(log) {}
  void write(std::span<const std::uint8_t> bytes) override {
    inner_->write(bytes);
    if (bytes.size() > 3) {
      std::lock_guard lock(log_.mu);
      log_.frames.push_back({static_cast<proto::MsgType>(bytes[3]), bytes[2], std::chrono::steady_clock::now()});
    }
  }
  std::size_t read_some(std::span<std::uint8_t> b, std::chrono::milliseconds t) override { return inner_->read_some(b, t); }
  void close() override { inner_->close(); }
  [[nodiscard]] std::string describe() const override { return "recording(" + inner_->describe() + ")"; }

 private:
  std::unique_ptr<link::Transport> inner_;
  WireLog& log_;
};

}  // namespace telearm::testing
