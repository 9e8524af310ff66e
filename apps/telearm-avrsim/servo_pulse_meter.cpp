// servo_pulse_meter.cpp — edge bookkeeping for one servo pin (see servo_pulse_meter.hpp).
#include "servo_pulse_meter.hpp"

#include <cmath>

namespace telearm::avrsim {

ServoPulseMeter::ServoPulseMeter(std::uint32_t f_cpu_hz, double nominal_period_us)
    : f_cpu_hz_(f_cpu_hz),
      nominal_period_cycles_(
          static_cast<std::uint64_t>(std::llround(nominal_period_us * 1e-6 * f_cpu_hz))) {}

void ServoPulseMeter::on_level(std::uint64_t cycle, bool high) {
  if (high == high_) return;
  high_ = high;
  if (high) {
    if (last_rise_) period_cycles_ = cycle - *last_rise_;
    last_rise_ = cycle;
  } else if (last_rise_) {
    // A fall without a preceding rise (pin driven low at boot) is not a pulse.
    width_cycles_ = cycle - *last_rise_;
    last_fall_ = cycle;
    ++pulse_count_;
  }
}

PulseReading ServoPulseMeter::reading(std::uint64_t now_cycle) const {
  PulseReading r;
  const std::uint64_t stale = stale_after_cycles();
  // A pin stuck high has no recent fall, so its last width is stale as well.
  if (width_cycles_ && last_fall_ && now_cycle - *last_fall_ <= stale && !(high_ && now_cycle - *last_rise_ > stale))
    r.pulse_us = cycles_to_us(*width_cycles_);
  if (period_cycles_ && last_rise_ && now_cycle - *last_rise_ <= stale)
    r.period_us = cycles_to_us(*period_cycles_);
  return r;
}

double ServoPulseMeter::cycles_to_us(std::uint64_t cycles) const {
  return static_cast<double>(cycles) * 1e6 / static_cast<double>(f_cpu_hz_);
}

std::uint64_t ServoPulseMeter::stale_after_cycles() const {
  return 2 * (period_cycles_ ? *period_cycles_ : nominal_period_cycles_);
}

}  // namespace telearm::avrsim
