// servo_pin_monitor.cpp — pin IRQ hooks and the "pulses" report line (see the header).
#include "servo_pin_monitor.hpp"

#include <cmath>
#include <nlohmann/json.hpp>

#include "simulated_mcu.hpp"

extern "C" {
#include <sim_avr.h>
#include <sim_irq.h>
}

namespace telearm::avrsim {
namespace {

// Three decimals = 1 ns: finer than one 16 MHz cycle (62.5 ns), shorter lines than full doubles.
nlohmann::ordered_json rounded(std::optional<double> v) {
  if (!v) return nullptr;
  return std::round(*v * 1000.0) / 1000.0;
}

}  // namespace

ServoPinMonitor::ServoPinMonitor(SimulatedMcu& mcu, std::optional<ServoResponseParams> servo_model)
    : mcu_(mcu) {
  pins_.reserve(kServoChannels);
  for (std::size_t i = 0; i < kServoChannels; ++i) {
    Pin pin{this, ServoPulseMeter(mcu.f_cpu_hz()), std::nullopt, mcu.cycle()};
    if (servo_model) pin.model.emplace(*servo_model);
    pins_.push_back(std::move(pin));
  }
  for (std::size_t i = 0; i < kServoChannels; ++i) {
    const ServoChannel& ch = kServoChannelTable[i];
    avr_irq_register_notify(mcu.port_pin_irq(ch.port, ch.bit), on_pin, &pins_[i]);
  }
}

void ServoPinMonitor::on_pin(avr_irq_t*, std::uint32_t value, void* param) {
  auto* pin = static_cast<Pin*>(param);
  // avr->cycle is the cycle of the instruction that wrote the port: exact edge time.
  const std::uint64_t now = pin->owner->mcu_.cycle();
  const std::uint64_t pulses_before = pin->meter.pulse_count();
  pin->meter.on_level(now, value != 0);
  // A servo reacts to each pulse as it ends, so the model takes its new target here, not at the
  // (coarser, configurable) report rate.
  if (pin->model && pin->meter.pulse_count() != pulses_before) {
    pin->owner->advance_model(*pin, now);
    pin->model->set_pulse(pin->meter.reading(now).pulse_us);
  }
}

void ServoPinMonitor::advance_model(Pin& pin, std::uint64_t now_cycle) {
  pin.model->advance(static_cast<double>(now_cycle - pin.model_cycle) / mcu_.f_cpu_hz());
  pin.model_cycle = now_cycle;
}

std::string ServoPinMonitor::report_line() {
  const std::uint64_t now = mcu_.cycle();

  nlohmann::ordered_json pulse = nlohmann::ordered_json::array();
  nlohmann::ordered_json period = nlohmann::ordered_json::array();
  nlohmann::ordered_json measured = nlohmann::ordered_json::array();
  bool have_model = false;
  for (Pin& pin : pins_) {
    const PulseReading r = pin.meter.reading(now);
    pulse.push_back(rounded(r.pulse_us));
    period.push_back(rounded(r.period_us));
    if (pin.model) {
      have_model = true;
      advance_model(pin, now);
      if (!r.pulse_us) pin.model->set_pulse(std::nullopt);  // signal lost: the horn holds
      measured.push_back(rounded(pin.model->angle_deg()));
    }
  }
  nlohmann::ordered_json line = {{"event", "pulses"},
                         {"t_s", std::round(mcu_.time_s() * 1e6) / 1e6},
                         {"pulse_us", pulse},
                         {"period_us", period}};
  if (have_model) line["measured_deg"] = measured;
  return line.dump();
}

}  // namespace telearm::avrsim
