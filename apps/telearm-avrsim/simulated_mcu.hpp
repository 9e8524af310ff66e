// simulated_mcu.hpp — one AVR microcontroller running a firmware ELF inside libsimavr.
//
// Owns the avr_t: loads and checks the ELF, picks MCU and clock (the ELF's .mmcu section wins
// over the command line, as in simavr's own run_avr), silences simavr's stdout chatter (stdout is
// our JSON channel) and removes its built-in real-time sleeping (WallClockPacer paces instead).
#pragma once

#include <cstdint>
#include <span>
#include <string>

struct avr_t;
struct avr_irq_t;

namespace telearm::avrsim {

struct McuOptions {
  std::string elf_path;
  std::string mcu = "atmega328p";   // used when the ELF carries no .mmcu section
  std::uint32_t f_cpu_hz = 16000000;  // likewise
  int simavr_log_level = 2;         // simavr LOG_ERROR; messages go to stderr
};

class SimulatedMcu {
 public:
  enum class State { running, done, crashed };

  // Throws std::runtime_error with a message that names the file and the fix.
  explicit SimulatedMcu(const McuOptions& options);
  ~SimulatedMcu();
  SimulatedMcu(const SimulatedMcu&) = delete;
  SimulatedMcu& operator=(const SimulatedMcu&) = delete;

  // Run instructions until the cycle counter reaches cycle_limit or the firmware stops.
  State run_until(std::uint64_t cycle_limit);

  [[nodiscard]] avr_t* avr() const { return avr_; }
  [[nodiscard]] std::uint64_t cycle() const;
  [[nodiscard]] double time_s() const;
  [[nodiscard]] const std::string& mcu_name() const { return mcu_name_; }
  [[nodiscard]] std::uint32_t f_cpu_hz() const { return f_cpu_hz_; }
  // Notes on how the ELF overrode the command line, for stderr.
  [[nodiscard]] const std::string& notes() const { return notes_; }

  // The IRQ of one I/O port pin (port 'B', 'D', ...), for edge hooks and VCD traces.
  [[nodiscard]] avr_irq_t* port_pin_irq(char port, int pin) const;
  // The simulated EEPROM itself (writes by the firmware land here), e.g. to persist it.
  [[nodiscard]] std::span<std::uint8_t> eeprom() const;

  // One of the UART's IRQs (UART_IRQ_INPUT, UART_IRQ_OUTPUT, ...).
  [[nodiscard]] avr_irq_t* uart_irq(char uart, int which) const;

 private:
  avr_t* avr_ = nullptr;
  std::string mcu_name_;
  std::uint32_t f_cpu_hz_ = 0;
  std::string notes_;
};

}  // namespace telearm::avrsim
