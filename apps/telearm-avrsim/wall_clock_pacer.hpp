// wall_clock_pacer.hpp — keeps simulated time in step with the wall clock at a chosen speed.
//
// simavr runs as fast as the host allows; a simulated arm the station talks to must instead run
// in real time, or timeouts, watchdogs and servo motion would all be distorted. The pacer says how
// long to sleep before simulating further. Pure logic with the clock passed in, so it is testable.
#pragma once

#include <chrono>
#include <cstdint>

namespace telearm::avrsim {

class WallClockPacer {
 public:
  using Clock = std::chrono::steady_clock;

  // speed: simulated seconds per wall second; 0 = as fast as possible. max_lag_s: when the
  // simulation falls this far behind (slow host), forget the debt instead of sprinting to repay
  // it, so a stall does not become a burst of fast-forwarded firmware time. It is kept far below
  // the firmware's 250 ms link watchdog: a sprint squeezes up to max_lag_s of the firmware's time
  // into a moment in which the host's frames still come at the wall clock's pace, so at 250 ms a
  // busy host alone made the firmware see the host silent for its whole watchdog (a link lost in
  // the browser suites with a compiler running beside them). A stall now costs the firmware at
  // most 20 ms of compressed time: it sees a real device's view of a slow host, frames that come
  // late and together.
  explicit WallClockPacer(double speed, double max_lag_s = 0.02);

  void start(double sim_time_s, Clock::time_point now);

  // Wall seconds to wait before the simulation may pass sim_time_s; 0 when behind or unpaced.
  [[nodiscard]] double wait_s(double sim_time_s, Clock::time_point now);

  [[nodiscard]] std::uint64_t rebase_count() const { return rebase_count_; }
  [[nodiscard]] double speed() const { return speed_; }

 private:
  double speed_;
  double max_lag_s_;
  double sim_origin_s_ = 0.0;
  Clock::time_point wall_origin_{};
  std::uint64_t rebase_count_ = 0;
};

}  // namespace telearm::avrsim
