// legacy_thesis_link.cpp — pacing, confirmation and resend logic for the thesis protocol.
#include "telearm/link/legacy_thesis_link.hpp"

#include <algorithm>
#include <cmath>
#include <thread>
#include <vector>

namespace telearm::link {

LegacyThesisLink::LegacyThesisLink(std::unique_ptr<Transport> transport, LegacyOptions options)
    : transport_(std::move(transport)), opt_(options), busy_until_(Clock::now() + options.boot_allowance) {}

double LegacyThesisLink::sweep_seconds(const ServoDegrees& from, const ServoDegrees& to) {
  double sq = 0;
  for (std::size_t i = 0; i < from.size(); ++i) {
    const double d = to[i] - from[i];
    sq += d * d;
  }
  return std::floor(0.9 * std::sqrt(sq)) * 0.010;  // whole steps of 10 ms
}

void LegacyThesisLink::wait_until_idle() const { std::this_thread::sleep_until(busy_until_); }

LegacyResult LegacyThesisLink::send_target(const ServoDegrees& degrees) {
  LegacyResult r;
  for (std::size_t i = 0; i < degrees.size(); ++i) {
    r.sent[i] = std::clamp(degrees[i], 0, 180);
    if (r.sent[i] != degrees[i]) r.clamped_mask = static_cast<std::uint8_t>(r.clamped_mask | (1u << i));
  }
  std::vector<std::uint8_t> packet{kLegacyControl};
  for (int d : r.sent) packet.push_back(static_cast<std::uint8_t>(d));

  // While it sweeps the device reads nothing; a packet sent now would only wait in its buffer
  // behind whatever else we send, so we keep at most one packet outstanding and send it when
  // the device is about to listen (the 0xFB still has a margin for the sweep's own jitter).
  for (r.tries = 1; r.tries <= opt_.max_tries; ++r.tries) {
    const auto now = Clock::now();
    auto deadline = std::max(now, busy_until_) + opt_.confirm_margin;
    transport_->write(packet);
    while (Clock::now() < deadline) {
      std::uint8_t b[16];
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
      const std::size_t n = transport_->read_some(b, std::max(left, std::chrono::milliseconds(1)));
      for (std::size_t i = 0; i < n; ++i) {
        if (b[i] == kLegacyConfirmed) {
          r.confirmed = true;
        } else if (b[i] == kLegacyResend && !r.resend_requested) {
          // The device discarded one byte that was not 0xFA (noise ahead of our packet). If
          // our 0xFA was intact its 0xFB follows within a few byte times; if not, resend soon.
          r.resend_requested = true;
          deadline = std::min(deadline, Clock::now() + std::chrono::milliseconds(100));
        }
      }
      if (r.confirmed) break;
    }
    if (r.confirmed) break;
    // No 0xFB: resending is safe, since a repeated target is idempotent and angle bytes (<= 180)
    // can never be mistaken for 0xFA when the device resynchronises byte by byte.
  }
  if (!r.confirmed) {
    r.message = "thesis controller did not confirm (0xFB) after " + std::to_string(opt_.max_tries) +
                " tries on " + transport_->describe() + "; check the port and 9600 baud";
    return r;
  }
  r.sweep_s = sweep_seconds(position_, r.sent);
  position_ = r.sent;
  busy_until_ = Clock::now() + std::chrono::microseconds(static_cast<long>(r.sweep_s * 1e6));
  r.message = "confirmed";
  return r;
}

}  // namespace telearm::link
