// Host-side HAL for running the firmware core in unit tests and under libFuzzer: a clock the
// test advances by hand, UART byte queues, the six servo outputs as plain values, a 1 KB EEPROM
// (erased = 0xFF, like a fresh ATmega328P) that survives a simulated reboot, and fault switches
// (full TX buffer, EEPROM that does not keep writes, reset cause).
#ifndef TELEARM_FIRMWARE_HAL_HOST_HOST_HAL_HPP
#define TELEARM_FIRMWARE_HAL_HOST_HOST_HAL_HPP

#include <array>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <vector>

#include "telearm/link/protocol/protocol_v1.hpp"

namespace telearm::fw {

class HostHal {
 public:
  static constexpr size_t kEepromSize = 1024;  // ATmega328P

  // ---- HAL interface (firmware/core/hal.hpp) ----
  uint32_t millis() const { return now_ms; }
  // Each call advances by us_per_call: models how long a loop iteration takes.
  uint16_t micros16() {
    const uint32_t v = now_ms * 1000u + micros_spent;
    micros_spent += us_per_call;
    return static_cast<uint16_t>(v);
  }
  bool uart_read(uint8_t& byte) {
    if (rx.empty()) return false;
    byte = rx.front();
    rx.pop_front();
    return true;
  }
  bool uart_write(const uint8_t* data, uint8_t length) {
    if (tx_full) return false;
    tx.insert(tx.end(), data, data + length);
    return true;
  }
  uint16_t uart_take_overruns() { return take(pending_overruns); }
  uint16_t uart_take_framing_errors() { return take(pending_framing_errors); }
  void servo_write(uint8_t channel, uint16_t pulse_us) {
    pulse_us_.at(channel) = pulse_us;
    ++servo_writes;
  }
  void servo_enable(bool on) { outputs_on = on; }
  void eeprom_read(uint16_t address, uint8_t* data, uint8_t length) const {
    for (uint8_t i = 0; i < length; ++i) data[i] = eeprom.at(address + i);
  }
  void eeprom_write(uint16_t address, const uint8_t* data, uint8_t length) {
    ++eeprom_writes;
    if (eeprom_broken) return;
    for (uint8_t i = 0; i < length; ++i) eeprom.at(address + i) = data[i];
  }
  void watchdog_kick() { ++watchdog_kicks; }
  bool reset_was_watchdog() const { return watchdog_reset; }

  // ---- test side ----
  // What a servo actually receives: 0 while outputs are off (no pulses at all).
  uint16_t emitted_us(uint8_t channel) const { return outputs_on ? pulse_us_.at(channel) : 0; }
  uint16_t pulse_us(uint8_t channel) const { return pulse_us_.at(channel); }

  void push_rx(const std::vector<uint8_t>& bytes) { rx.insert(rx.end(), bytes.begin(), bytes.end()); }

  // A power cycle keeps the EEPROM and loses everything else.
  void power_cycle() {
    const auto kept = eeprom;
    *this = HostHal{};
    eeprom = kept;
  }

  uint32_t now_ms = 0;
  uint16_t us_per_call = 0;
  uint32_t micros_spent = 0;
  std::deque<uint8_t> rx;
  std::vector<uint8_t> tx;
  bool tx_full = false;
  uint16_t pending_overruns = 0;
  uint16_t pending_framing_errors = 0;
  bool outputs_on = false;
  uint32_t servo_writes = 0;
  std::array<uint8_t, kEepromSize> eeprom = filled_eeprom();
  bool eeprom_broken = false;
  uint32_t eeprom_writes = 0;
  uint32_t watchdog_kicks = 0;
  bool watchdog_reset = false;

 private:
  static uint16_t take(uint16_t& counter) {
    const uint16_t v = counter;
    counter = 0;
    return v;
  }
  static std::array<uint8_t, kEepromSize> filled_eeprom() {
    std::array<uint8_t, kEepromSize> e{};
    e.fill(0xFF);
    return e;
  }

  std::array<uint16_t, protocol::kServoCount> pulse_us_{};
};

}  // namespace telearm::fw

#endif
