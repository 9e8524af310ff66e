// servo_pin_monitor.hpp — watches the six servo pins of the simulated arm controller.
//
// Arduino pins 3, 5, 6, 9, 10, 11 (PD3, PD5, PD6, PB1, PB2, PB3) carry base, shoulder, elbow,
// wrist pitch, wrist roll and gripper (docs/thesis.md §2). The firmware toggles them in software from a
// timer ISR, and simavr raises the IOPORT pin IRQ at each PORT write, so the CPU cycle of every
// edge is known exactly. Hardware PWM (OCnx) would not raise those IRQs; our firmware does not
// use it. Each pin feeds a ServoPulseMeter and, optionally, a ServoResponseModel.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "servo_pulse_meter.hpp"
#include "servo_response_model.hpp"

struct avr_irq_t;

namespace telearm::avrsim {

class SimulatedMcu;

struct ServoChannel {
  const char* name;
  int arduino_pin;
  char port;
  int bit;
};

inline constexpr std::size_t kServoChannels = 6;
inline constexpr std::array<ServoChannel, kServoChannels> kServoChannelTable{{
    {"base", 3, 'D', 3},
    {"shoulder", 5, 'D', 5},
    {"elbow", 6, 'D', 6},
    {"wrist_pitch", 9, 'B', 1},
    {"wrist_roll", 10, 'B', 2},
    {"gripper", 11, 'B', 3},
}};

class ServoPinMonitor {
 public:
  // servo_model: empty = report pulses only; set = also integrate a modelled horn per channel.
  ServoPinMonitor(SimulatedMcu& mcu, std::optional<ServoResponseParams> servo_model);
  ServoPinMonitor(const ServoPinMonitor&) = delete;
  ServoPinMonitor& operator=(const ServoPinMonitor&) = delete;

  // One "pulses" JSON line (no newline) for simulated time now; advances the servo models to now.
  [[nodiscard]] std::string report_line();

  [[nodiscard]] const ServoPulseMeter& meter(std::size_t channel) const { return pins_[channel].meter; }

 private:
  struct Pin {
    ServoPinMonitor* owner = nullptr;
    ServoPulseMeter meter;
    std::optional<ServoResponseModel> model;
    std::uint64_t model_cycle = 0;  // simulated time the model has been advanced to
  };
  void advance_model(Pin& pin, std::uint64_t now_cycle);
  static void on_pin(avr_irq_t* irq, std::uint32_t value, void* param);

  SimulatedMcu& mcu_;
  std::vector<Pin> pins_;  // fixed size after construction: IRQ hooks hold pointers into it
};

}  // namespace telearm::avrsim
