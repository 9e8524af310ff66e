// input_clock.hpp — one client's link as the station sees it (docs/api.md "Inputs over a real
// network"): the round trip measured by the server's own WebSocket pings, the client's clock
// offset and jitter estimated from the send times its inputs carry, and the verdict on each
// motion input: run it (with the staleness window and the speed scale the servo applies), or drop
// it as out of order or older than its time to live.
//
//   InputClock clock;                           // one per WebSocket client, on its strand
//   clock.on_pong(rtt);                         // each answered ping
//   const InputVerdict v = clock.judge(m, t_arrival);
//   if (!v.accepted) reply stale_input v.why;   // else m.timing = v.timing, forward
//
// Rules, each with its reason:
// - Out of order: a message with `seq` not above the last accepted one's is dropped (TCP keeps
//   order, so this is a replayed or duplicated input, or a client bug; it would move the arm
//   backwards in time).
// - Age: with `t_client_ms`, apparent delay a = arrival (station clock) - t_client_ms. Its
//   minimum over the last kWindow is the clock offset plus the fastest one-way trip, taken as
//   half the smallest round trip. An input's age is a - min(a) + rtt_min / 2: what it waited
//   beyond the fastest trip plus that trip. Older than `ttl_ms` (default kDefaultTtl, 10..1000)
//   is dropped: after a stall the queued inputs arrive at once and would replay old intent.
// - Jitter: RFC 3550's estimator, J += (|D| - J) / 16 with D the change of a between inputs.
// - Staleness window for velocity inputs: the larger of 100 ms + 3 J and the longest gap between
//   their arrivals in the last kGapWindow plus kGapMarginMs (which also sees a sender whose timer
//   runs late now and then); at most kMaxStaleAfterMs (300 ms, the servo's own bound too):
//   a steady stream over a jittery link keeps moving, a gap longer than that still stops the arm.
// - Speed scale: 1 up to 100 ms round trip, falling linearly to 0.25 at 400 ms and staying there
//   (the operator's correction arrives a round trip late: slower motion, smaller overshoot). The
//   round trip is the smallest in the window: a link's latency, not one late pong on a busy host.
#pragma once

#include "telearm/api/commands.hpp"

#include <chrono>
#include <cstdint>
#include <deque>
#include <optional>
#include <string>

namespace telearm::server {

/// The servo's hard bound on a velocity input's window (motion::kMaxStaleAfterS, in ms; the
/// input clock test checks they agree).
inline constexpr double kMaxStaleAfterMs = 300;

struct InputVerdict {
  bool accepted = true;
  std::string why;          ///< when dropped: "jog: seq 41 after 42 (out of order)", "... 612 ms old, TTL 500 ms"
  api::InputTiming timing;  ///< when accepted: what the servo applies
  double age_ms = -1;       ///< the estimated age, -1 when the message carried no t_client_ms
};

struct InputClockStats {
  double rtt_ms = -1;      ///< the last answered ping's round trip (-1: none yet)
  double rtt_min_ms = -1;  ///< the smallest in the window
  double jitter_ms = 0;    ///< RFC 3550 interarrival jitter of the timed inputs
  double longest_gap_ms = 0;  ///< between the velocity inputs' arrivals, in the last kGapWindow
  double stale_after_ms = 0;
  double speed_scale = 1;
  double last_age_ms = -1;
  std::uint64_t dropped_old = 0, dropped_out_of_order = 0, timed_inputs = 0;
};

class InputClock {
 public:
  using Clock = std::chrono::steady_clock;
  static constexpr std::chrono::seconds kWindow{10};
  static constexpr double kDefaultTtlMs = 500;
  static constexpr std::chrono::seconds kGapWindow{3};
  static constexpr double kGapMarginMs = 30;

  /// A ping answered after `rtt`, at `now`.
  void on_pong(Clock::duration rtt, Clock::time_point now = Clock::now());

  /// The verdict on a motion input that arrived at `arrival` (non-motion messages pass with the
  /// default timing; their seq still counts).
  InputVerdict judge(const api::Message& m, Clock::time_point arrival = Clock::now());

  InputClockStats stats() const;

  /// The rules alone (documented above), for the tests and the docs.
  static double stale_after_ms_for(double jitter_ms, double longest_gap_ms = 0);
  static double speed_scale_for(double rtt_ms);

 private:
  struct Sample {
    Clock::time_point t;
    double v;
  };
  // A monotonic deque keeps the window's minimum in O(1) amortised.
  static void push_min(std::deque<Sample>& d, Clock::time_point t, double v);
  static void expire(std::deque<Sample>& d, Clock::time_point now, Clock::duration window = kWindow);
  double longest_gap_ms() const { return gap_max_.empty() ? 0 : -gap_max_.front().v; }

  std::optional<std::uint64_t> last_seq_;
  std::deque<Sample> apparent_min_, rtt_min_;
  double rtt_ms_ = -1;
  std::optional<double> last_apparent_;
  double jitter_ms_ = 0;
  std::optional<Clock::time_point> last_velocity_arrival_;
  std::deque<Sample> gap_max_;  // negated gaps: push_min keeps the window's longest
  double last_age_ms_ = -1;
  std::uint64_t dropped_old_ = 0, dropped_order_ = 0, timed_ = 0;
};

}  // namespace telearm::server
