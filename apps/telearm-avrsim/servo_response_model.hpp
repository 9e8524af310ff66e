// servo_response_model.hpp — how a hobby servo's horn follows the pulses it is sent.
//
// The "measured" arm of the simulator: a first-order follower (proportional position loop, time
// constant tau) whose speed saturates at the servo's rated speed (datasheets say "0.15 s / 60°").
// Pure logic, integrated in simulated time, so the arm moves the same at any --speed.
#pragma once

#include <optional>

namespace telearm::avrsim {

struct ServoResponseParams {
  double seconds_per_60deg = 0.15;  // rated no-load speed: 0.15 s per 60° = 400 °/s
  double time_constant_s = 0.02;    // first-order lag of the servo's own position loop
  double min_pulse_us = 500.0;      // pulse for 0°
  double max_pulse_us = 2500.0;     // pulse for range_deg
  double range_deg = 180.0;
  double initial_deg = 90.0;  // where the horn rests at power-on, before any pulse arrives
};

class ServoResponseModel {
 public:
  explicit ServoResponseModel(const ServoResponseParams& params);

  // Angle a pulse asks for, clamped to the mechanical range (servos ignore out-of-range pulses
  // by hitting their end stops).
  [[nodiscard]] double pulse_to_deg(double pulse_us) const;

  // The pulse currently on the wire; empty means no signal, and an unsignalled servo holds
  // where it is rather than moving.
  void set_pulse(std::optional<double> pulse_us);

  // Advance the horn by dt_s seconds of simulated time.
  void advance(double dt_s);

  [[nodiscard]] double angle_deg() const { return angle_deg_; }
  [[nodiscard]] std::optional<double> target_deg() const { return target_deg_; }
  [[nodiscard]] double max_rate_deg_per_s() const { return max_rate_deg_per_s_; }

 private:
  ServoResponseParams params_;
  double max_rate_deg_per_s_;
  double angle_deg_;
  std::optional<double> target_deg_;
};

}  // namespace telearm::avrsim
