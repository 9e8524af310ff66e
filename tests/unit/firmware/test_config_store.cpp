// EEPROM configuration image: defaults are valid, images round trip, and any corruption — every
// single-bit flip of a stored image, a fresh chip, a stored but invalid config — falls back.
#include <gtest/gtest.h>

#include <cstdint>
#include <random>

#include "firmware/core/config_store.hpp"
#include "firmware/hal/host/host_hal.hpp"

namespace proto = telearm::protocol;
namespace fw = telearm::fw;

namespace {
proto::DeviceConfig custom_config() {
  proto::DeviceConfig c = fw::default_config();
  for (int i = 0; i < 6; ++i) {
    c.servo[i].min_us = static_cast<uint16_t>(900 + i);
    c.servo[i].max_us = static_cast<uint16_t>(2100 - i);
    c.servo[i].home_us = static_cast<uint16_t>(1400 + 10 * i);
    c.servo[i].max_speed_us_per_s = static_cast<uint16_t>(500 + i);
  }
  c.watchdog_ms = 400;
  c.telemetry_period_ms = 100;
  c.flags = proto::kConfigFlagHoldHomeAtBoot;
  return c;
}
bool same(const proto::DeviceConfig& a, const proto::DeviceConfig& b) {
  uint8_t ia[fw::kConfigImageSize], ib[fw::kConfigImageSize];
  return fw::build_config_image(a, ia) && fw::build_config_image(b, ib) &&
         std::equal(ia, ia + sizeof ia, ib);
}
}  // namespace

TEST(ConfigStore, DefaultsPassValidationAndMatchTheDocument) {
  const proto::DeviceConfig d = fw::default_config();
  EXPECT_TRUE(proto::check_config(d).ok);
  EXPECT_EQ(d.watchdog_ms, 250);
  EXPECT_EQ(d.servo[0].home_us, 1500);
  EXPECT_EQ(d.flags & proto::kConfigFlagHoldHomeAtBoot, 0);  // outputs off at boot
}

TEST(ConfigStore, FreshEepromGivesDefaults) {
  fw::HostHal hal;
  proto::DeviceConfig c;
  EXPECT_FALSE(fw::load_config(hal, c));
  EXPECT_TRUE(same(c, fw::default_config()));
}

TEST(ConfigStore, SaveThenLoadRoundTrips) {
  fw::HostHal hal;
  ASSERT_TRUE(fw::save_config(hal, custom_config()));
  proto::DeviceConfig c;
  EXPECT_TRUE(fw::load_config(hal, c));
  EXPECT_TRUE(same(c, custom_config()));
}

TEST(ConfigStore, EverySingleBitFlipOfTheImageFallsBackToDefaults) {
  fw::HostHal hal;
  ASSERT_TRUE(fw::save_config(hal, custom_config()));
  for (size_t byte = 0; byte < fw::kConfigImageSize; ++byte) {
    for (int bit = 0; bit < 8; ++bit) {
      fw::HostHal h = hal;
      h.eeprom[byte] = static_cast<uint8_t>(h.eeprom[byte] ^ (1u << bit));
      proto::DeviceConfig c;
      // The SEQ byte of the stored frame is not meaningful but is CRC-covered: still rejected.
      EXPECT_FALSE(fw::load_config(h, c)) << "byte " << byte << " bit " << bit;
      EXPECT_TRUE(same(c, fw::default_config()));
    }
  }
}

TEST(ConfigStore, StoredButInvalidConfigIsRejected) {
  proto::DeviceConfig bad = custom_config();
  bad.servo[3].min_us = 2200;  // above max: check_config fails, though the CRC is right
  uint8_t image[fw::kConfigImageSize];
  ASSERT_TRUE(fw::build_config_image(bad, image));
  fw::HostHal hal;
  hal.eeprom_write(fw::kConfigEepromAddress, image, fw::kConfigImageSize);
  proto::DeviceConfig c;
  EXPECT_FALSE(fw::load_config(hal, c));
  EXPECT_TRUE(same(c, fw::default_config()));
}

TEST(ConfigStore, SaveReportsAnEepromThatDoesNotKeepData) {
  fw::HostHal hal;
  hal.eeprom_broken = true;
  EXPECT_FALSE(fw::save_config(hal, custom_config()));
}
