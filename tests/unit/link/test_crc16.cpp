// CRC-16/CCITT-FALSE: the catalogue check value, and the fast byte-wise form against the
// bit-at-a-time definition on seeded random data.
#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <vector>

#include "telearm/link/protocol/crc16.hpp"

namespace proto = telearm::protocol;

TEST(Crc16, CatalogueCheckValue) {
  const uint8_t text[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  EXPECT_EQ(proto::crc16_ccitt(text, sizeof text), 0x29B1);
  EXPECT_EQ(proto::crc16_ccitt(text, 0), 0xFFFF);  // init, no xorout
}

TEST(Crc16, FastFormMatchesBitwiseDefinition) {
  std::mt19937 rng(20140601);
  for (int trial = 0; trial < 2000; ++trial) {
    std::vector<uint8_t> data(static_cast<size_t>(rng() % 80));
    for (auto& b : data) b = static_cast<uint8_t>(rng());
    uint16_t reference = proto::kCrc16Init;
    for (uint8_t b : data) reference = proto::crc16_ccitt_update_bitwise(reference, b);
    ASSERT_EQ(proto::crc16_ccitt(data.data(), data.size()), reference) << "trial " << trial;
  }
}

TEST(Crc16, UsableAtCompileTime) {
  constexpr uint8_t one[] = {0x00};
  static_assert(proto::crc16_ccitt(one, 1) == proto::crc16_ccitt_update_bitwise(0xFFFF, 0x00));
  SUCCEED();
}
