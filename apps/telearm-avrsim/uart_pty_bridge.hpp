// uart_pty_bridge.hpp — connects a simulated UART to a pseudo-terminal of this process's own.
//
// Why not simavr's uart_pty part: it links every instance to the fixed name /tmp/simavr-uart0,
// so two simulators cannot run at once, and it pumps bytes from a second thread. This bridge is
// single-threaded (serviced from the run loop between simulation slices) and its pty name comes
// from openpty, so any number of instances coexist.
//
// Host -> MCU: bytes read from the pty master wait in a queue and enter the UART only while the
// UART says it has room (simavr's XON/XOFF IRQs around its 64-byte RX FIFO); simavr then hands
// them to the firmware at the configured baud rate. Nothing is dropped: when the queue is full we
// stop reading the master and the host's writes block, like hardware flow control.
// Byte timing: simavr 1.6 always counts a parity bit, so an 8N1 byte would take 11 bit times
// instead of 10 and the simulated link would run 9 % slow; the bridge re-derives the byte time
// from the UART registers (data, parity, stop bits) after the firmware configures it.
// MCU -> host: bytes the firmware transmits go to the master. While no host has the slave open
// they are dropped (and counted), as a serial line with nobody listening would lose them; a
// reopened pty therefore never starts with stale replies.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <string>
#include <vector>

struct avr_irq_t;
struct avr_uart_t;

namespace telearm::avrsim {

class SimulatedMcu;

struct UartPtyStats {
  std::uint64_t bytes_to_mcu = 0;
  std::uint64_t bytes_from_mcu = 0;
  std::uint64_t bytes_dropped_no_host = 0;   // transmitted while no host had the pty open
  std::uint64_t bytes_dropped_overflow = 0;  // host had it open but did not read
  // CPU cycles of the first byte handed to the UART and of the last byte the firmware sent
  // (0 = none yet): link activity in simulated time, independent of wall-clock noise.
  std::uint64_t first_to_mcu_cycle = 0;
  std::uint64_t last_from_mcu_cycle = 0;
};

class UartPtyBridge {
 public:
  // Creates the pty (raw mode) and hooks UART `uart` ('0' = USART0) of the MCU.
  UartPtyBridge(SimulatedMcu& mcu, char uart);
  ~UartPtyBridge();
  UartPtyBridge(const UartPtyBridge&) = delete;
  UartPtyBridge& operator=(const UartPtyBridge&) = delete;

  [[nodiscard]] const std::string& pty_path() const { return pty_path_; }

  // Move bytes both ways without blocking. Call between simulation slices.
  void service();

  // For the run loop's sleep: the master fd to wait on (-1 while no host has the slave open,
  // since a hung-up master polls readable forever) and the events of interest.
  [[nodiscard]] int wait_fd() const;
  [[nodiscard]] short wait_events() const;

  [[nodiscard]] bool host_connected() const { return host_connected_; }
  [[nodiscard]] const UartPtyStats& stats() const { return stats_; }

 private:
  static void on_uart_output(avr_irq_t* irq, std::uint32_t value, void* param);
  static void on_uart_xon(avr_irq_t* irq, std::uint32_t value, void* param);
  static void on_uart_xoff(avr_irq_t* irq, std::uint32_t value, void* param);

  void correct_byte_time();
  void update_host_connected();
  void read_from_host();
  void feed_uart();
  void write_to_host();

  int master_fd_ = -1;
  std::string pty_path_;
  avr_irq_t* uart_input_irq_ = nullptr;
  avr_uart_t* uart_ = nullptr;
  SimulatedMcu& mcu_;  // simavr's UART state, for the byte-time correction
  bool uart_has_room_ = false;  // no room until the firmware enables its receiver (first XON)
  bool host_connected_ = false;
  std::deque<std::uint8_t> to_mcu_;
  std::vector<std::uint8_t> to_host_;
  UartPtyStats stats_;
};

}  // namespace telearm::avrsim
