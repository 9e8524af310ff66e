// ATmega328P HAL (16 MHz): USART0 at 115200 8N1 with interrupt-driven RX/TX rings, six servo
// pulse trains generated in software from Timer1 compare interrupts (Arduino pins 3, 5, 6, 9,
// 10, 11 = PD3, PD5, PD6, PB1, PB2, PB3; 50 Hz; 0.5 µs resolution), a 1 kHz millisecond clock
// on Timer0, EEPROM through avr-libc, and the hardware watchdog; in the leader build also the
// six potentiometers on ADC0..ADC5 (A0..A5). Implementation: avr_hal.cpp.
#ifndef TELEARM_FIRMWARE_HAL_AVR_AVR_HAL_HPP
#define TELEARM_FIRMWARE_HAL_AVR_AVR_HAL_HPP

#include <stdint.h>

namespace telearm {
namespace fw {

class AvrHal {
 public:
  // Configures every peripheral and enables interrupts. Servo outputs start off.
  void init();

  uint32_t millis();
  uint16_t micros16();
  bool uart_read(uint8_t& byte);
  bool uart_write(const uint8_t* data, uint8_t length);
  uint16_t uart_take_overruns();
  uint16_t uart_take_framing_errors();
  void servo_write(uint8_t channel, uint16_t pulse_us);
  void servo_enable(bool on);
  void eeprom_read(uint16_t address, uint8_t* data, uint8_t length);
  void eeprom_write(uint16_t address, const uint8_t* data, uint8_t length);
  void watchdog_kick();
  bool reset_was_watchdog();
#if defined(TELEARM_FW_LEADER) && TELEARM_FW_LEADER
  // Leader build: the latest conversion of ADC0..ADC5 (10-bit, AVcc reference). The ADC
  // interrupt converts the six one after another (~104 us each), so each is at most ~0.7 ms old.
  void adc_read(uint16_t counts[6]);
#endif
};

}  // namespace fw
}  // namespace telearm

#endif
