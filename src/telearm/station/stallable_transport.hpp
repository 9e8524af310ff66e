// A transport that discards the host's writes while a shared flag is set: what
// BackendTestHooks::stall_link does (robot_backend.hpp). To the device it looks like a cable that
// stopped carrying our bytes — a protocol-v1 device still sends its telemetry, bus servos that
// hear nothing answer nothing. Used by the session backends and the bus backend.
#pragma once

#include "telearm/link/transport.hpp"

#include <atomic>
#include <memory>
#include <utility>

namespace telearm::station {

class StallableTransport final : public link::Transport {
 public:
  StallableTransport(std::unique_ptr<link::Transport> inner, std::shared_ptr<std::atomic<bool>> stalled)
      : inner_(std::move(inner)), stalled_(std::move(stalled)) {}
  void write(std::span<const std::uint8_t> bytes) override {
    if (!stalled_->load()) inner_->write(bytes);
  }
  std::size_t read_some(std::span<std::uint8_t> buffer, std::chrono::milliseconds timeout) override {
    return inner_->read_some(buffer, timeout);
  }
  void close() override { inner_->close(); }
  [[nodiscard]] std::string describe() const override { return inner_->describe(); }

 private:
  std::unique_ptr<link::Transport> inner_;
  std::shared_ptr<std::atomic<bool>> stalled_;
};

}  // namespace telearm::station
