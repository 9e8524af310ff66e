// wall_clock_pacer.cpp — sleep-when-ahead pacing of simulated time (see the header).
#include "wall_clock_pacer.hpp"

#include <stdexcept>

namespace telearm::avrsim {

WallClockPacer::WallClockPacer(double speed, double max_lag_s) : speed_(speed), max_lag_s_(max_lag_s) {
  if (!(speed >= 0.0)) throw std::invalid_argument("speed must be >= 0 (0 = as fast as possible)");
}

void WallClockPacer::start(double sim_time_s, Clock::time_point now) {
  sim_origin_s_ = sim_time_s;
  wall_origin_ = now;
}

double WallClockPacer::wait_s(double sim_time_s, Clock::time_point now) {
  if (speed_ == 0.0) return 0.0;
  const double wall_elapsed_s = std::chrono::duration<double>(now - wall_origin_).count();
  const double sim_allowed_s = sim_origin_s_ + wall_elapsed_s * speed_;
  const double ahead_sim_s = sim_time_s - sim_allowed_s;
  if (ahead_sim_s >= 0.0) return ahead_sim_s / speed_;
  if (-ahead_sim_s / speed_ > max_lag_s_) {
    start(sim_time_s, now);
    ++rebase_count_;
  }
  return 0.0;
}

}  // namespace telearm::avrsim
