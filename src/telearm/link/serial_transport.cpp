// serial_transport.cpp — Boost.Asio serial_port setup; the descriptor then belongs to FdTransport.
#include "telearm/link/serial_transport.hpp"

#include <termios.h>
#include <unistd.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/serial_port.hpp>

namespace telearm::link {
namespace {

int open_raw(const std::string& device, unsigned baud) {
  namespace asio = boost::asio;
  asio::io_context io;
  asio::serial_port port(io);
  boost::system::error_code ec;
  port.open(device, ec);
  if (ec) throw TransportError("cannot open serial device '" + device + "': " + ec.message());
  using sp = asio::serial_port_base;
  port.set_option(sp::baud_rate(baud), ec);
  if (ec) throw TransportError("serial device '" + device + "': cannot set " + std::to_string(baud) + " baud: " + ec.message());
  port.set_option(sp::character_size(8));
  port.set_option(sp::parity(sp::parity::none));
  port.set_option(sp::stop_bits(sp::stop_bits::one));
  port.set_option(sp::flow_control(sp::flow_control::none));
  // Asio leaves VMIN/VTIME and HUPCL as they were; reads are polled, so only make sure nothing
  // buffered from a previous user is mistaken for a reply.
  const int fd = port.native_handle();
  ::tcflush(fd, TCIOFLUSH);
  // Boost 1.74 has no serial_port::release(): keep a duplicate (the tty settings belong to the
  // device, not the descriptor) and let the port close its own.
  const int owned = ::dup(fd);
  if (owned < 0) throw TransportError("serial device '" + device + "': dup failed");
  return owned;  // FdTransport owns the descriptor from here on
}

}  // namespace

SerialTransport::SerialTransport(const std::string& device, unsigned baud)
    : FdTransport(open_raw(device, baud), "serial " + device + " @" + std::to_string(baud)) {}

SerialTransport::~SerialTransport() = default;

TransportFactory serial_factory(std::string device, unsigned baud) {
  return [device = std::move(device), baud]() -> std::unique_ptr<Transport> {
    return std::make_unique<SerialTransport>(device, baud);
  };
}

}  // namespace telearm::link
