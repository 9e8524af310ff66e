// CRC-32C: the catalogue check value, the compile-time table against the bit-at-a-time
// definition on seeded random data, and the error classes docs/protocol.md claims it detects.
#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <vector>

#include "telearm/link/protocol/crc32c.hpp"

namespace proto = telearm::protocol;

namespace {
uint32_t bitwise(const std::vector<uint8_t>& data) {
  uint32_t c = proto::kCrc32cInit;
  for (uint8_t b : data) c = proto::crc32c_update_bitwise(c, b);
  return proto::crc32c_finish(c);
}
}  // namespace

TEST(Crc32c, CatalogueCheckValue) {
  const uint8_t text[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  EXPECT_EQ(proto::crc32c(text, sizeof text), 0xE3069283u);
  EXPECT_EQ(proto::crc32c(text, 0), 0x00000000u);  // init and xorout cancel on empty input
}

TEST(Crc32c, TableFormMatchesBitwiseDefinition) {
  std::mt19937 rng(20140601);
  for (int trial = 0; trial < 2000; ++trial) {
    std::vector<uint8_t> data(static_cast<size_t>(rng() % 80));
    for (auto& b : data) b = static_cast<uint8_t>(rng());
    ASSERT_EQ(proto::crc32c(data.data(), data.size()), bitwise(data)) << "trial " << trial;
  }
}

TEST(Crc32c, DetectsEveryErrorOfUpToThreeBitsInAMaximalFrame) {
  // 71 CRC-covered bytes (LEN, SEQ, TYPE, 64 payload bytes... plus slack): exhaustive for 1 and
  // 2 bits, seeded sample for 3 (the polynomial's Hamming distance at this length is 6).
  std::mt19937 rng(3);
  std::vector<uint8_t> data(71);
  for (auto& b : data) b = static_cast<uint8_t>(rng());
  const uint32_t good = bitwise(data);
  const size_t bits = data.size() * 8;
  auto flip = [&](size_t bit) { data[bit / 8] = static_cast<uint8_t>(data[bit / 8] ^ (1u << (bit % 8))); };
  for (size_t a = 0; a < bits; ++a) {
    flip(a);
    ASSERT_NE(proto::crc32c(data.data(), data.size()), good) << a;
    for (size_t b = a + 1; b < bits; ++b) {
      flip(b);
      ASSERT_NE(proto::crc32c(data.data(), data.size()), good) << a << "," << b;
      flip(b);
    }
    flip(a);
  }
  for (int trial = 0; trial < 200000; ++trial) {
    const size_t a = rng() % bits, b = rng() % bits, c = rng() % bits;
    if (a == b || b == c || a == c) continue;
    flip(a);
    flip(b);
    flip(c);
    ASSERT_NE(proto::crc32c(data.data(), data.size()), good) << a << "," << b << "," << c;
    flip(a);
    flip(b);
    flip(c);
  }
}

TEST(Crc32c, DetectsEveryBurstUpToThirtyTwoBits) {
  std::mt19937 rng(4);
  std::vector<uint8_t> data(40);
  for (auto& b : data) b = static_cast<uint8_t>(rng());
  const uint32_t good = bitwise(data);
  for (int trial = 0; trial < 20000; ++trial) {
    std::vector<uint8_t> d = data;
    const size_t len = 1 + rng() % 32;                   // burst length in bits
    const size_t start = rng() % (d.size() * 8 - len + 1);
    for (size_t i = 0; i < len; ++i) {
      // First and last bit of the burst always flipped; the inside random.
      if (i == 0 || i == len - 1 || (rng() & 1)) {
        const size_t bit = start + i;
        d[bit / 8] = static_cast<uint8_t>(d[bit / 8] ^ (1u << (bit % 8)));
      }
    }
    ASSERT_NE(proto::crc32c(d.data(), d.size()), good) << "burst " << len << " at " << start;
  }
}
