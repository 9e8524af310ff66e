// fd_transport.hpp — Transport over a POSIX file descriptor (serial tty, pty, socket).
//
// Reads use poll() with the caller's deadline; POLLHUP/POLLERR, EIO and end-of-file all mean the
// peer is gone (a pty whose simulator exited, a USB adapter unplugged) and raise TransportError,
// as does a failed write (EIO on a hung-up tty, EPIPE on a socket): the session treats each as a
// link loss at once.
#pragma once

#include <atomic>
#include <string>

#include "telearm/link/transport.hpp"

namespace telearm::link {

class FdTransport : public Transport {
 public:
  // Takes ownership of `fd` (closed by close() or the destructor).
  FdTransport(int fd, std::string description);
  ~FdTransport() override;
  FdTransport(const FdTransport&) = delete;
  FdTransport& operator=(const FdTransport&) = delete;

  void write(std::span<const std::uint8_t> bytes) override;
  std::size_t read_some(std::span<std::uint8_t> buffer, std::chrono::milliseconds timeout) override;
  void close() override;
  [[nodiscard]] std::string describe() const override { return description_; }

 protected:
  [[nodiscard]] int fd() const { return fd_.load(); }

 private:
  std::atomic<int> fd_;
  std::string description_;
  bool is_socket_ = false;  // write with send(MSG_NOSIGNAL)
};

}  // namespace telearm::link
