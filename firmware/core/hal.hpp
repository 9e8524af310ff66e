// The hardware abstraction the firmware core is written against. It is a compile-time
// interface (the core is a template over the HAL type) rather than a virtual one: on the AVR a
// vtable would live in RAM and every call would be indirect. hal/avr/avr_hal.hpp talks to the
// ATmega328P registers; hal/host/host_hal.hpp simulates time, UART, servos and EEPROM for tests.
//
// A HAL type provides, with these exact meanings:
//
//   uint32_t millis();                 ms since boot, monotonic, wraps after 49 days
//   uint16_t micros16();               free-running µs counter; only differences masked with
//                                      kMicros16Mask are meaningful (AVR: Timer1 / 2)
//   bool uart_read(uint8_t& byte);     next received byte, false when none is buffered
//   bool uart_write(const uint8_t* data, uint8_t length);
//                                      queues all bytes or none (false: TX buffer too full);
//                                      never blocks, so a slow link cannot stall the loop
//   uint16_t uart_take_overruns();     bytes lost since the last call (ring full, UART DOR)
//   uint16_t uart_take_framing_errors();  UART stop-bit errors since the last call
//   void servo_write(uint8_t channel, uint16_t pulse_us);   pulse width of one channel
//   void servo_enable(bool on);        false: all outputs low at once, no pulses
//   void eeprom_read(uint16_t address, uint8_t* data, uint8_t length);
//   void eeprom_write(uint16_t address, const uint8_t* data, uint8_t length);  may block
//   void watchdog_kick();              resets the hardware watchdog
//   bool reset_was_watchdog();         the last reset came from the hardware watchdog
#ifndef TELEARM_FIRMWARE_CORE_HAL_HPP
#define TELEARM_FIRMWARE_CORE_HAL_HPP

#include <stdint.h>

namespace telearm {
namespace fw {

constexpr uint16_t kMicros16Mask = 0x7FFF;

}  // namespace fw
}  // namespace telearm

#endif
