// servo_pulse_meter.hpp — turns the edges of one simulated servo pin into pulse width and period.
//
// Pure logic (no simavr): the harness feeds it the CPU cycle of every level change it sees on a
// pin, and asks for the latest complete pulse at report time. Cycle counts, not wall time, are the
// clock, so the measurement is exact to one CPU cycle whatever the wall-clock pacing does.
#pragma once

#include <cstdint>
#include <optional>

namespace telearm::avrsim {

struct PulseReading {
  std::optional<double> pulse_us;   // high time of the last complete pulse; empty when stale
  std::optional<double> period_us;  // rising edge to rising edge; empty when stale
};

class ServoPulseMeter {
 public:
  // f_cpu_hz converts cycles to microseconds. nominal_period_us is the staleness yardstick until
  // a period has been measured (hobby servos: 20000 µs, 50 Hz).
  explicit ServoPulseMeter(std::uint32_t f_cpu_hz, double nominal_period_us = 20000.0);

  // The pin is at `high` from `cycle` on. Repeated levels are ignored: simavr raises pin IRQs on
  // every PORT write, not only on changes.
  void on_level(std::uint64_t cycle, bool high);

  // Latest pulse and period as seen at `now_cycle`. A reading goes stale (empty) when no falling
  // edge (pulse) or rising edge (period) came within two periods: a channel that stopped pulsing
  // must read as "no pulse", not as its last value.
  [[nodiscard]] PulseReading reading(std::uint64_t now_cycle) const;

  [[nodiscard]] std::uint64_t pulse_count() const { return pulse_count_; }

 private:
  [[nodiscard]] double cycles_to_us(std::uint64_t cycles) const;
  [[nodiscard]] std::uint64_t stale_after_cycles() const;

  std::uint32_t f_cpu_hz_;
  std::uint64_t nominal_period_cycles_;
  bool high_ = false;  // simavr starts every port pin low after reset
  std::optional<std::uint64_t> last_rise_;
  std::optional<std::uint64_t> last_fall_;
  std::optional<std::uint64_t> width_cycles_;
  std::optional<std::uint64_t> period_cycles_;
  std::uint64_t pulse_count_ = 0;
};

}  // namespace telearm::avrsim
