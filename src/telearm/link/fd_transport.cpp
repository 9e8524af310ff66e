// fd_transport.cpp — poll/read/write over an owned descriptor, errors mapped to TransportError.
#include "telearm/link/fd_transport.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace telearm::link {

FdTransport::FdTransport(int fd, std::string description) : fd_(fd), description_(std::move(description)) {
  // Non-blocking, so a write to a stalled peer can be bounded by poll rather than hang.
  const int flags = fcntl(fd, F_GETFL);
  if (flags >= 0) fcntl(fd, F_SETFL, flags | O_NONBLOCK);
  // A write to a socket whose peer is gone raises SIGPIPE, which would kill a process that did
  // not ignore it; send(MSG_NOSIGNAL) turns it into EPIPE, a link loss like any other.
  struct stat st{};
  is_socket_ = fstat(fd, &st) == 0 && S_ISSOCK(st.st_mode);
}

FdTransport::~FdTransport() { close(); }

void FdTransport::close() {
  const int fd = fd_.exchange(-1);
  if (fd >= 0) ::close(fd);
}

void FdTransport::write(std::span<const std::uint8_t> bytes) {
  std::size_t done = 0;
  int stalled_ms = 0;
  while (done < bytes.size()) {
    const int fd = fd_.load();
    if (fd < 0) throw TransportError(description_ + ": closed");
    const ssize_t n = is_socket_ ? ::send(fd, bytes.data() + done, bytes.size() - done, MSG_NOSIGNAL)
                                 : ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
      stalled_ms = 0;
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && errno != EAGAIN) throw TransportError(description_ + ": write: " + std::strerror(errno));
    // Output buffer full: a serial line drains at its baud rate; 2 s without progress is a dead peer.
    if (stalled_ms >= 2000) throw TransportError(description_ + ": write stalled for 2 s");
    pollfd pfd{fd, POLLOUT, 0};
    ::poll(&pfd, 1, 10);
    stalled_ms += 10;
  }
}

std::size_t FdTransport::read_some(std::span<std::uint8_t> buffer, std::chrono::milliseconds timeout) {
  const int fd = fd_.load();
  if (fd < 0) throw TransportError(description_ + ": closed");
  pollfd pfd{fd, POLLIN, 0};
  const int r = ::poll(&pfd, 1, static_cast<int>(timeout.count()));
  if (r < 0) {
    if (errno == EINTR) return 0;
    throw TransportError(description_ + ": poll: " + std::strerror(errno));
  }
  if (r == 0) return 0;
  if (pfd.revents & POLLIN) {
    const ssize_t n = ::read(fd, buffer.data(), buffer.size());
    if (n > 0) return static_cast<std::size_t>(n);
    if (n == 0) throw TransportError(description_ + ": end of file (device gone)");
    if (errno == EAGAIN || errno == EINTR) return 0;
    throw TransportError(description_ + ": read: " + std::strerror(errno));
  }
  // POLLHUP/POLLERR without data: the other end closed (pty master gone, USB unplugged).
  throw TransportError(description_ + ": hang-up (device gone)");
}

}  // namespace telearm::link
