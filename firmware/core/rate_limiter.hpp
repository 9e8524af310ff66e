// Time-based slew limiting of one servo pulse: move toward the target by speed x elapsed time,
// carrying the sub-microsecond remainder so the result is exact (floor(v t / 1000) µs after t ms)
// however the elapsed time is chopped up by the main loop. Never blocks, never overshoots.
#ifndef TELEARM_FIRMWARE_CORE_RATE_LIMITER_HPP
#define TELEARM_FIRMWARE_CORE_RATE_LIMITER_HPP

#include <stdint.h>

namespace telearm {
namespace fw {

struct RateLimitedPulse {
  uint16_t current_us = 0;
  uint16_t target_us = 0;
  uint16_t speed_us_per_s = 0;
  uint16_t remainder = 0;  // µs·ms / 1000 not yet spent, < 1000

  // Stop where we are (disarm, link loss, estop): the target becomes the current pulse.
  void hold() {
    target_us = current_us;
    remainder = 0;
  }

  // Advances by elapsed_ms (<= 60000 so the product stays in 32 bits); true if current changed.
  bool advance(uint16_t elapsed_ms) {
    if (current_us == target_us) {
      remainder = 0;
      return false;
    }
    const uint32_t budget = remainder + static_cast<uint32_t>(speed_us_per_s) * elapsed_ms;
    if (budget < 1000u) {  // common case, and it avoids a 32-bit division on the AVR
      remainder = static_cast<uint16_t>(budget);
      return false;
    }
    const uint32_t step = budget / 1000u;
    remainder = static_cast<uint16_t>(budget - step * 1000u);
    const uint16_t distance = current_us < target_us ? static_cast<uint16_t>(target_us - current_us)
                                                     : static_cast<uint16_t>(current_us - target_us);
    if (step >= distance) {
      current_us = target_us;
      remainder = 0;
    } else if (current_us < target_us) {
      current_us = static_cast<uint16_t>(current_us + step);
    } else {
      current_us = static_cast<uint16_t>(current_us - step);
    }
    return true;
  }
};

}  // namespace fw
}  // namespace telearm

#endif
