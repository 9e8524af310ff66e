// input_clock.cpp — one client's link timing and the verdict on its inputs (input_clock.hpp).
#include "telearm/server/input_clock.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

namespace telearm::server {

namespace {

bool is_motion_input(const api::Message& m) {
  return m.is<api::JointJog>() || m.is<api::ToolTwist>() || m.is<api::JointTarget>() || m.is<api::ToolPose>();
}
bool is_velocity_input(const api::Message& m) { return m.is<api::JointJog>() || m.is<api::ToolTwist>(); }

double ms(InputClock::Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(t.time_since_epoch()).count();
}

}  // namespace

double InputClock::stale_after_ms_for(double jitter_ms, double longest_gap_ms) {
  const double by_jitter = 100.0 + 3.0 * std::max(jitter_ms, 0.0);
  const double by_gaps = longest_gap_ms > 0 ? longest_gap_ms + kGapMarginMs : 0.0;
  return std::clamp(std::max(by_jitter, by_gaps), 100.0, kMaxStaleAfterMs);
}

double InputClock::speed_scale_for(double rtt_ms) {
  if (!(rtt_ms > 100)) return 1.0;  // also: no measurement yet
  return std::max(0.25, 1.0 - 0.75 * (rtt_ms - 100.0) / 300.0);
}

void InputClock::push_min(std::deque<Sample>& d, Clock::time_point t, double v) {
  while (!d.empty() && d.back().v >= v) d.pop_back();
  d.push_back({t, v});
}

void InputClock::expire(std::deque<Sample>& d, Clock::time_point now, Clock::duration window) {
  // The newest sample always stays: a client that went quiet keeps its last estimate.
  while (d.size() > 1 && now - d.front().t > window) d.pop_front();
}

void InputClock::on_pong(Clock::duration rtt, Clock::time_point now) {
  rtt_ms_ = std::max(0.0, std::chrono::duration<double, std::milli>(rtt).count());
  push_min(rtt_min_, now, rtt_ms_);
  expire(rtt_min_, now);
}

InputVerdict InputClock::judge(const api::Message& m, Clock::time_point arrival) {
  InputVerdict v;
  if (m.seq) {
    if (last_seq_ && *m.seq <= *last_seq_) {
      ++dropped_order_;
      v.accepted = false;
      v.why = fmt::format("{}: seq {} after {} (out of order or repeated): dropped", m.type(), *m.seq, *last_seq_);
      return v;
    }
    last_seq_ = *m.seq;
  }
  if (m.t_client_ms) {
    ++timed_;
    const double a = ms(arrival) - *m.t_client_ms;
    if (last_apparent_) jitter_ms_ += (std::abs(a - *last_apparent_) - jitter_ms_) / 16.0;
    last_apparent_ = a;
    push_min(apparent_min_, arrival, a);
    expire(apparent_min_, arrival);
    const double half_rtt = rtt_min_.empty() ? 0.0 : rtt_min_.front().v / 2;
    v.age_ms = a - apparent_min_.front().v + half_rtt;
    last_age_ms_ = v.age_ms;
    const double ttl = m.ttl_ms.value_or(kDefaultTtlMs);
    if (is_motion_input(m) && v.age_ms > ttl) {
      ++dropped_old_;
      v.accepted = false;
      v.why = fmt::format("{}: {:.0f} ms old (estimated) and its time to live is {:.0f} ms: dropped", m.type(), v.age_ms, ttl);
      return v;
    }
  }
  if (is_velocity_input(m)) {
    if (last_velocity_arrival_) {
      // A gap of a second or more is a pause between two jogs, not the stream's rhythm.
      const double gap = std::chrono::duration<double, std::milli>(arrival - *last_velocity_arrival_).count();
      if (gap < 1000) push_min(gap_max_, arrival, -gap);
    }
    expire(gap_max_, arrival, kGapWindow);
    last_velocity_arrival_ = arrival;
    // Only a client that sends its times gets a window of its own; others keep the servo's.
    if (m.t_client_ms) v.timing.stale_after_s = stale_after_ms_for(jitter_ms_, longest_gap_ms()) / 1000.0;
    // The smallest recent round trip: the link's latency, not a scheduling hiccup of one ping.
    v.timing.speed_scale = speed_scale_for(rtt_min_.empty() ? -1 : rtt_min_.front().v);
  }
  return v;
}

InputClockStats InputClock::stats() const {
  InputClockStats s;
  s.rtt_ms = rtt_ms_;
  s.rtt_min_ms = rtt_min_.empty() ? -1 : rtt_min_.front().v;
  s.jitter_ms = jitter_ms_;
  s.stale_after_ms = stale_after_ms_for(jitter_ms_, longest_gap_ms());
  s.longest_gap_ms = longest_gap_ms();
  s.speed_scale = speed_scale_for(s.rtt_min_ms);
  s.last_age_ms = last_age_ms_;
  s.dropped_old = dropped_old_;
  s.dropped_out_of_order = dropped_order_;
  s.timed_inputs = timed_;
  return s;
}

}  // namespace telearm::server
