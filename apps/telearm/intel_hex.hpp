// Intel HEX (the image avr-objcopy -O ihex writes and avrdude flashes): parsed and checked
// record by record, so `telearm flash` refuses a damaged or foreign file before avrdude runs.
#pragma once

#include <cstdint>
#include <fmt/format.h>
#include <istream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace telearm::cli {

struct HexImage {
  std::map<std::uint32_t, std::uint8_t> bytes;  // address -> byte (data records only)
  std::size_t size() const { return bytes.size(); }
  std::uint32_t end() const { return bytes.empty() ? 0 : bytes.rbegin()->first + 1; }
  /// The image's bytes from address 0 to end(), 0xff (erased flash) where no record wrote.
  std::vector<std::uint8_t> flat() const {
    std::vector<std::uint8_t> out(end(), 0xff);
    for (const auto& [a, b] : bytes) out[a] = b;
    return out;
  }
};

/// Throws std::invalid_argument "line N: expected ..., got ..." on the first bad record; `name`
/// prefixes the message.
inline HexImage parse_intel_hex(std::istream& in, const std::string& name) {
  const auto nibble = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
  };
  HexImage img;
  std::uint32_t base = 0;
  bool eof = false;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const auto bad = [&](const std::string& what) {
      return std::invalid_argument(fmt::format("{}: line {}: {} (not an Intel HEX file as avr-objcopy -O ihex writes)", name, n, what));
    };
    if (eof) throw bad("expected nothing after the end-of-file record, got more records");
    if (line[0] != ':') throw bad(fmt::format("expected a record starting with ':', got '{}'", line.substr(0, 16)));
    if (line.size() < 11 || line.size() % 2 == 0) throw bad(fmt::format("expected an odd length of at least 11 characters, got {}", line.size()));
    std::vector<std::uint8_t> rec;
    for (std::size_t i = 1; i + 1 < line.size(); i += 2) {
      const int hi = nibble(line[i]), lo = nibble(line[i + 1]);
      if (hi < 0 || lo < 0) throw bad(fmt::format("expected hex digits, got '{}' at column {}", line.substr(i, 2), i + 1));
      rec.push_back(static_cast<std::uint8_t>(hi * 16 + lo));
    }
    const std::size_t count = rec[0];
    if (rec.size() != count + 5) throw bad(fmt::format("expected {} data bytes (the record's count), got {}", count, rec.size() - 5));
    std::uint8_t sum = 0;
    for (std::uint8_t b : rec) sum = static_cast<std::uint8_t>(sum + b);
    if (sum != 0) throw bad(fmt::format("checksum mismatch (the bytes sum to 0x{:02x}, expected 0x00)", sum));
    const std::uint32_t addr = static_cast<std::uint32_t>(rec[1] << 8 | rec[2]);
    switch (rec[3]) {
      case 0x00:
        for (std::size_t i = 0; i < count; ++i) img.bytes[base + addr + static_cast<std::uint32_t>(i)] = rec[4 + i];
        break;
      case 0x01: eof = true; break;
      case 0x02:
        if (count != 2) throw bad("expected 2 bytes in an extended segment address record");
        base = static_cast<std::uint32_t>(rec[4] << 8 | rec[5]) << 4;
        break;
      case 0x04:
        if (count != 2) throw bad("expected 2 bytes in an extended linear address record");
        base = static_cast<std::uint32_t>(rec[4] << 8 | rec[5]) << 16;
        break;
      case 0x03:
      case 0x05: break;  // start addresses: nothing to flash
      default: throw bad(fmt::format("expected record type 00..05, got {:02x}", rec[3]));
    }
  }
  if (!eof) throw std::invalid_argument(fmt::format("{}: expected an end-of-file record (:00000001FF), the file ends without one (truncated?)", name));
  if (img.bytes.empty()) throw std::invalid_argument(fmt::format("{}: expected data records, found none", name));
  return img;
}

}  // namespace telearm::cli
