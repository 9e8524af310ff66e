// servo_response_model.cpp — rate-limited first-order servo follower (see the header).
#include "servo_response_model.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace telearm::avrsim {

ServoResponseModel::ServoResponseModel(const ServoResponseParams& params)
    : params_(params),
      max_rate_deg_per_s_(60.0 / params.seconds_per_60deg),
      angle_deg_(params.initial_deg) {
  if (!(params.seconds_per_60deg > 0.0))
    throw std::invalid_argument("servo speed must be > 0 s per 60 deg");
  if (!(params.time_constant_s >= 0.0)) throw std::invalid_argument("servo time constant must be >= 0 s");
  if (!(params.max_pulse_us > params.min_pulse_us))
    throw std::invalid_argument("servo pulse range: max must exceed min");
  if (!(params.range_deg > 0.0)) throw std::invalid_argument("servo range must be > 0 deg");
}

double ServoResponseModel::pulse_to_deg(double pulse_us) const {
  const double fraction = (pulse_us - params_.min_pulse_us) / (params_.max_pulse_us - params_.min_pulse_us);
  return std::clamp(fraction, 0.0, 1.0) * params_.range_deg;
}

void ServoResponseModel::set_pulse(std::optional<double> pulse_us) {
  if (pulse_us)
    target_deg_ = pulse_to_deg(*pulse_us);
  else
    target_deg_.reset();
}

void ServoResponseModel::advance(double dt_s) {
  if (!target_deg_ || dt_s <= 0.0) return;
  // Sub-steps of at most 1 ms keep the explicit integration of the lag well inside its
  // stability limit (tau = 20 ms) and make the result independent of the report rate.
  constexpr double kMaxStep_s = 1e-3;
  const int steps = std::max(1, static_cast<int>(std::ceil(dt_s / kMaxStep_s)));
  const double h = dt_s / steps;
  for (int i = 0; i < steps; ++i) {
    const double error = *target_deg_ - angle_deg_;
    double step = params_.time_constant_s > 0.0 ? error / params_.time_constant_s * h : error;
    const double max_step = max_rate_deg_per_s_ * h;
    step = std::clamp(step, -max_step, max_step);
    // Never step past the target: a position loop does not overshoot in this model.
    if (std::abs(step) > std::abs(error)) step = error;
    angle_deg_ += step;
  }
}

}  // namespace telearm::avrsim
