// Firmware entry point for the ATmega328P: the register HAL and the portable controller,
// joined by a loop that never blocks.
#include "firmware/core/controller.hpp"
#include "firmware/hal/avr/avr_hal.hpp"

namespace {
// Globals rather than locals of main(): they count as static RAM in avr-size's report, so the
// build's RAM check sees them, and they do not sit on the 2 KB stack.
telearm::fw::AvrHal g_hal;
telearm::fw::Controller<telearm::fw::AvrHal> g_controller(g_hal);
}  // namespace

int main() {
  g_hal.init();
  g_controller.boot();
  for (;;) g_controller.step();
}
