// transport.hpp — the narrow byte transport every link backend is written against.
//
// Three operations (write, read with a deadline, close) are all a session needs, so the same
// session code runs over a serial port, a pty into the simulated firmware, a socketpair in unit
// tests, or a proxy that corrupts bytes. A failure that means "the device went away" (EIO, HUP,
// a closed peer) is a TransportError, which sessions answer by reconnecting; a read that merely
// times out returns 0 bytes.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <stdexcept>
#include <string>

namespace telearm::link {

// The device disappeared or the port failed: reopen to continue.
class TransportError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Transport {
 public:
  virtual ~Transport() = default;

  // Writes all bytes or throws TransportError. Safe to call from one thread while another
  // thread is inside read_some (the session writes from callers' threads, reads from its own).
  virtual void write(std::span<const std::uint8_t> bytes) = 0;

  // Waits up to `timeout` for at least one byte; returns how many were stored (0 = timeout).
  // Throws TransportError when the peer is gone.
  virtual std::size_t read_some(std::span<std::uint8_t> buffer, std::chrono::milliseconds timeout) = 0;

  // Releases the port; further calls throw TransportError. Idempotent.
  virtual void close() = 0;

  // For messages: "serial /dev/ttyACM0 @115200", "pty /dev/pts/7", ...
  [[nodiscard]] virtual std::string describe() const = 0;
};

// Opens a fresh transport (throws on failure). Sessions keep one to reopen after a loss.
using TransportFactory = std::function<std::unique_ptr<Transport>()>;

}  // namespace telearm::link
