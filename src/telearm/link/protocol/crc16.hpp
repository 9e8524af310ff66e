// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0x0000; check value
// 0x29B1 over "123456789"), the checksum of every protocol v1 frame. Header-only and table-less
// so the same code runs on the ATmega328P (no 512-byte table in 2 KB of RAM / flash budget) and
// on the host.
#ifndef TELEARM_LINK_PROTOCOL_CRC16_HPP
#define TELEARM_LINK_PROTOCOL_CRC16_HPP

#include <stddef.h>
#include <stdint.h>

#if defined(__AVR__)
#include <util/crc16.h>
#endif

namespace telearm {
namespace protocol {

constexpr uint16_t kCrc16Init = 0xFFFF;

// One byte into the running CRC. This is the shift/xor identity of the 0x1021 polynomial applied
// to a whole byte at once (the same algebra as avr-libc's _crc_xmodem_update), about 4x faster on
// AVR than the bit-at-a-time loop; crc16_ccitt_update_bitwise() is the reference it is tested
// against.
constexpr uint16_t crc16_ccitt_update(uint16_t crc, uint8_t byte) {
  crc = static_cast<uint16_t>((crc >> 8) | (crc << 8));
  crc = static_cast<uint16_t>(crc ^ byte);
  crc = static_cast<uint16_t>(crc ^ ((crc & 0xFFu) >> 4));
  crc = static_cast<uint16_t>(crc ^ (crc << 12));
  crc = static_cast<uint16_t>(crc ^ ((crc & 0xFFu) << 5));
  return crc;
}

// Textbook MSB-first definition, kept only as the oracle for the fast form above.
constexpr uint16_t crc16_ccitt_update_bitwise(uint16_t crc, uint8_t byte) {
  crc = static_cast<uint16_t>(crc ^ (static_cast<uint16_t>(byte) << 8));
  for (int bit = 0; bit < 8; ++bit) {
    const unsigned shifted = static_cast<unsigned>(crc) << 1;
    crc = static_cast<uint16_t>((crc & 0x8000u) ? (shifted ^ 0x1021u) : shifted);
  }
  return crc;
}

#if defined(__AVR__)
// On the AVR the shifts by 12, 5 and 4 above compile to bit loops (no barrel shifter), ~100
// cycles a byte; avr-libc's hand-written _crc_xmodem_update is the same MSB-first 0x1021 update
// (XMODEM differs from CCITT-FALSE only in its initial value, which the caller passes) in ~20.
inline uint16_t crc16_ccitt(const uint8_t* data, size_t length, uint16_t crc = kCrc16Init) {
  for (size_t i = 0; i < length; ++i) crc = _crc_xmodem_update(crc, data[i]);
  return crc;
}
#else
constexpr uint16_t crc16_ccitt(const uint8_t* data, size_t length, uint16_t crc = kCrc16Init) {
  for (size_t i = 0; i < length; ++i) crc = crc16_ccitt_update(crc, data[i]);
  return crc;
}
#endif

}  // namespace protocol
}  // namespace telearm

#endif
