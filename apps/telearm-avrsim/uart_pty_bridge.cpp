// uart_pty_bridge.cpp — openpty-based UART bridge with simavr XON/XOFF flow control (see header).
#include "uart_pty_bridge.hpp"

#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <string>

#include "simulated_mcu.hpp"

extern "C" {
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_regbit.h>
}

namespace telearm::avrsim {
namespace {

// Bytes waiting for the UART before we stop reading the master (backpressure to the host).
constexpr std::size_t kMaxQueuedToMcu = 4096;
// Unread replies kept for a host that has the pty open but is slow to read.
constexpr std::size_t kMaxQueuedToHost = 65536;

std::runtime_error sys_error(const std::string& what) {
  return std::runtime_error(what + ": " + std::strerror(errno));
}

avr_uart_t* find_uart(avr_t* avr, char name) {
  for (avr_io_t* io = avr->io_port; io; io = io->next) {
    // avr_uart_t starts with its avr_io_t, as every simavr peripheral does.
    if (io->kind && std::strcmp(io->kind, "uart") == 0 && reinterpret_cast<avr_uart_t*>(io)->name == name)
      return reinterpret_cast<avr_uart_t*>(io);
  }
  return nullptr;
}

}  // namespace

UartPtyBridge::UartPtyBridge(SimulatedMcu& mcu, char uart) : mcu_(mcu) {
  int slave_fd = -1;
  std::array<char, 256> name{};
  if (openpty(&master_fd_, &slave_fd, name.data(), nullptr, nullptr) != 0) throw sys_error("openpty");
  pty_path_ = name.data();

  // Raw mode on the line discipline: no echo, no CR/LF mangling, no signals from 0x03, bytes
  // delivered as they come. Settings belong to the pty and survive the host reopening the slave.
  termios tio{};
  if (tcgetattr(slave_fd, &tio) != 0) throw sys_error("tcgetattr on " + pty_path_);
  cfmakeraw(&tio);
  tio.c_cc[VMIN] = 1;
  tio.c_cc[VTIME] = 0;
  cfsetispeed(&tio, B115200);
  cfsetospeed(&tio, B115200);
  if (tcsetattr(slave_fd, TCSANOW, &tio) != 0) throw sys_error("tcsetattr on " + pty_path_);
  // We keep only the master: holding the slave too would hide the host's hang-ups and let
  // replies pile up for whoever opens the pty next.
  close(slave_fd);

  const int fl = fcntl(master_fd_, F_GETFL);
  if (fl < 0 || fcntl(master_fd_, F_SETFL, fl | O_NONBLOCK) != 0) throw sys_error("fcntl O_NONBLOCK");
  if (fcntl(master_fd_, F_SETFD, FD_CLOEXEC) != 0) throw sys_error("fcntl FD_CLOEXEC");

  uart_input_irq_ = mcu.uart_irq(uart, UART_IRQ_INPUT);
  uart_ = find_uart(mcu.avr(), uart);
  avr_irq_register_notify(mcu.uart_irq(uart, UART_IRQ_OUTPUT), on_uart_output, this);
  avr_irq_register_notify(mcu.uart_irq(uart, UART_IRQ_OUT_XON), on_uart_xon, this);
  avr_irq_register_notify(mcu.uart_irq(uart, UART_IRQ_OUT_XOFF), on_uart_xoff, this);
  update_host_connected();
}

UartPtyBridge::~UartPtyBridge() {
  if (master_fd_ >= 0) close(master_fd_);
}

void UartPtyBridge::on_uart_output(avr_irq_t*, std::uint32_t value, void* param) {
  auto* self = static_cast<UartPtyBridge*>(param);
  ++self->stats_.bytes_from_mcu;
  self->stats_.last_from_mcu_cycle = self->mcu_.cycle();
  if (!self->host_connected_) {
    ++self->stats_.bytes_dropped_no_host;
    return;
  }
  if (self->to_host_.size() >= kMaxQueuedToHost) {
    ++self->stats_.bytes_dropped_overflow;
    return;
  }
  self->to_host_.push_back(static_cast<std::uint8_t>(value));
}

// XON: the RX FIFO drained (firmware read UDR) or the receiver was enabled. Refill at once, inside
// the simulation step, as uart_pty does, so the firmware sees back-to-back bytes at line rate.
void UartPtyBridge::on_uart_xon(avr_irq_t*, std::uint32_t, void* param) {
  auto* self = static_cast<UartPtyBridge*>(param);
  self->uart_has_room_ = true;
  self->feed_uart();
}

// Never feed from here: simavr updates an IRQ's value only after its hooks return, and XOFF is
// a filtered IRQ, so an XOFF(1) raised by a FIFO we fill inside the XOFF(0) hook would be
// swallowed and bytes overrun. simavr always follows XOFF(0) with XON, which feeds.
void UartPtyBridge::on_uart_xoff(avr_irq_t*, std::uint32_t value, void* param) {
  static_cast<UartPtyBridge*>(param)->uart_has_room_ = value == 0;
}

void UartPtyBridge::feed_uart() {
  // Each raise may trigger XOFF synchronously (FIFO full), which clears uart_has_room_.
  while (uart_has_room_ && !to_mcu_.empty()) {
    const std::uint8_t byte = to_mcu_.front();
    to_mcu_.pop_front();
    if (stats_.bytes_to_mcu++ == 0) stats_.first_to_mcu_cycle = mcu_.cycle();
    avr_raise_irq(uart_input_irq_, byte);
  }
}

void UartPtyBridge::update_host_connected() {
  pollfd pfd{master_fd_, POLLIN, 0};
  // POLLHUP on the master means no process has the slave open right now.
  const bool connected = poll(&pfd, 1, 0) >= 0 && (pfd.revents & POLLHUP) == 0;
  if (!connected) to_host_.clear();  // a reply nobody can read is lost, not delayed
  host_connected_ = connected;
}

void UartPtyBridge::read_from_host() {
  std::array<std::uint8_t, 512> buf{};
  while (host_connected_ && to_mcu_.size() < kMaxQueuedToMcu) {
    const std::size_t room = std::min(buf.size(), kMaxQueuedToMcu - to_mcu_.size());
    const ssize_t n = read(master_fd_, buf.data(), room);
    if (n > 0) {
      to_mcu_.insert(to_mcu_.end(), buf.begin(), buf.begin() + n);
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    // EAGAIN: nothing more for now. EIO: the host closed the slave between our poll and read.
    if (n < 0 && errno == EIO) host_connected_ = false;
    break;
  }
}

void UartPtyBridge::write_to_host() {
  std::size_t done = 0;
  while (host_connected_ && done < to_host_.size()) {
    const ssize_t n = write(master_fd_, to_host_.data() + done, to_host_.size() - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    break;  // EAGAIN: the host is not reading; keep the rest for the next slice
  }
  to_host_.erase(to_host_.begin(), to_host_.begin() + static_cast<std::ptrdiff_t>(done));
}

void UartPtyBridge::correct_byte_time() {
  if (!uart_) return;
  avr_t* avr = uart_->io.avr;
  const std::uint32_t ubrr = avr_regbit_get(avr, uart_->ubrrl) | (avr_regbit_get(avr, uart_->ubrrh) << 8u);
  const std::uint64_t cycles_per_bit = (ubrr + 1u) * 8u * (avr_regbit_get(avr, uart_->u2x) ? 1u : 2u);
  static constexpr unsigned kDataBits[8] = {5, 6, 7, 8, 8, 8, 8, 9};  // UCSZn2:0, as simavr decodes it
  const unsigned data_bits = kDataBits[avr_regbit_get(avr, uart_->ucsz) | (avr_regbit_get(avr, uart_->ucsz2) << 2u)];
  // UPMn1:0 are bits 5:4 of UCSRnC on the ATmega USART; non-zero = a parity bit is sent.
  const unsigned parity_bits = uart_->r_ucsrc && ((avr->data[uart_->r_ucsrc] >> 4u) & 3u) ? 1u : 0u;
  const unsigned stop_bits = 1u + avr_regbit_get(avr, uart_->usbs);
  const std::uint64_t cycles = cycles_per_bit * (1u + data_bits + parity_bits + stop_bits);
  if (uart_->cycles_per_byte != cycles) uart_->cycles_per_byte = cycles;
}

void UartPtyBridge::service() {
  correct_byte_time();
  update_host_connected();
  read_from_host();
  feed_uart();
  write_to_host();
}

int UartPtyBridge::wait_fd() const { return host_connected_ ? master_fd_ : -1; }

short UartPtyBridge::wait_events() const {
  short events = 0;
  if (to_mcu_.size() < kMaxQueuedToMcu) events |= POLLIN;
  if (!to_host_.empty()) events |= POLLOUT;
  return events;
}

}  // namespace telearm::avrsim
