// CRC-32C (Castagnoli; reflected polynomial 0x82F63B78, init 0xFFFFFFFF, xorout 0xFFFFFFFF;
// check value 0xE3069283 over "123456789"), the checksum of every protocol v1 frame.
// Byte-wise with a 256-entry table computed at compile time; on the AVR the table lives in flash
// (PROGMEM, 1 KB) so it costs no RAM and ~30 cycles a byte. docs/protocol.md §2 says why 32 bits.
#ifndef TELEARM_LINK_PROTOCOL_CRC32C_HPP
#define TELEARM_LINK_PROTOCOL_CRC32C_HPP

#include <stddef.h>
#include <stdint.h>

#if defined(__AVR__)
#include <avr/pgmspace.h>
#define TELEARM_CRC_TABLE_STORAGE PROGMEM
#else
#define TELEARM_CRC_TABLE_STORAGE
#endif

namespace telearm {
namespace protocol {

constexpr uint32_t kCrc32cPolyReflected = 0x82F63B78u;
constexpr uint32_t kCrc32cInit = 0xFFFFFFFFu;
constexpr uint32_t kCrc32cXorOut = 0xFFFFFFFFu;

// Textbook LSB-first definition: the oracle for the table, and the table's generator.
constexpr uint32_t crc32c_update_bitwise(uint32_t crc, uint8_t byte) {
  crc ^= byte;
  for (int bit = 0; bit < 8; ++bit) crc = (crc >> 1) ^ ((crc & 1u) ? kCrc32cPolyReflected : 0u);
  return crc;
}

struct Crc32cTable {
  uint32_t entry[256];
};

constexpr Crc32cTable make_crc32c_table() {
  Crc32cTable t{};
  for (int i = 0; i < 256; ++i) t.entry[i] = crc32c_update_bitwise(0, static_cast<uint8_t>(i));
  return t;
}

// A function-local static, so every translation unit shares the one table (a namespace-scope
// static would give each its own copy and make the inline functions below refer to different
// objects). Constant-initialised: no guard variable, no start-up cost.
inline uint32_t crc32c_table_entry(uint8_t index) {
  static const Crc32cTable table TELEARM_CRC_TABLE_STORAGE = make_crc32c_table();
#if defined(__AVR__)
  return pgm_read_dword(&table.entry[index]);
#else
  return table.entry[index];
#endif
}

// Running form: start from kCrc32cInit, feed bytes, finish with crc32c_finish().
inline uint32_t crc32c_update(uint32_t crc, uint8_t byte) {
  return crc32c_table_entry(static_cast<uint8_t>((crc ^ byte) & 0xFFu)) ^ (crc >> 8);
}
constexpr uint32_t crc32c_finish(uint32_t crc) { return crc ^ kCrc32cXorOut; }

inline uint32_t crc32c(const uint8_t* data, size_t length) {
  uint32_t crc = kCrc32cInit;
  for (size_t i = 0; i < length; ++i) crc = crc32c_update(crc, data[i]);
  return crc32c_finish(crc);
}

}  // namespace protocol
}  // namespace telearm

#endif
