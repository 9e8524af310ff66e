// serial_transport.hpp — a serial device (USB-serial adapter, Arduino, or a pty) in raw mode.
//
// Opened and configured through Boost.Asio's serial_port (8N1, no flow control, any baud rate),
// which puts the tty in raw mode (no echo, no line discipline, no CR/LF translation); reads and
// writes then go through FdTransport's poll loop so every read has a deadline. Works on ptys,
// where the baud setting is accepted and ignored.
#pragma once

#include <memory>
#include <string>

#include "telearm/link/fd_transport.hpp"

namespace telearm::link {

class SerialTransport : public FdTransport {
 public:
  // Throws TransportError with the device path and the OS reason when it cannot be opened.
  SerialTransport(const std::string& device, unsigned baud);
  ~SerialTransport() override;
};

// A factory for sessions: each call opens `device` afresh.
TransportFactory serial_factory(std::string device, unsigned baud);

}  // namespace telearm::link
