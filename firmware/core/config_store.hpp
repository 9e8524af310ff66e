// Persistent device configuration: the safe defaults, and the EEPROM image that holds the
// operator's settings. The image is a magic, a layout version, then a complete protocol v1
// CONFIG_SET frame, so its CRC-32C and its validation are exactly the codec's; an image that
// fails any check (fresh chip, torn write, other firmware) yields the defaults.
#ifndef TELEARM_FIRMWARE_CORE_CONFIG_STORE_HPP
#define TELEARM_FIRMWARE_CORE_CONFIG_STORE_HPP

#include <stdint.h>

#include "telearm/link/protocol/protocol.hpp"

namespace telearm {
namespace fw {

namespace proto = ::telearm::protocol;

constexpr uint16_t kConfigEepromAddress = 0;
constexpr uint8_t kConfigMagic0 = 'T';
constexpr uint8_t kConfigMagic1 = 'A';
constexpr uint8_t kConfigLayoutVersion = 1;
constexpr uint8_t kConfigImageHeader = 3;
constexpr uint8_t kConfigFrameSize = proto::kFrameOverhead + proto::kDeviceConfigWireSize;
constexpr uint8_t kConfigImageSize = kConfigImageHeader + kConfigFrameSize;

// Used whenever the EEPROM image is unusable. Limits are the Arduino Servo library's
// 544..2400 µs (what the thesis's 0..180° commands mapped to); the speed, ~90°/s, is well below
// what a hobby servo does on its own, so a first move is slow and visible.
inline proto::DeviceConfig default_config() {
  proto::DeviceConfig c;
  for (uint8_t i = 0; i < proto::kServoCount; ++i) {
    c.servo[i].min_us = 544;
    c.servo[i].max_us = 2400;
    c.servo[i].max_speed_us_per_s = 1000;
    c.servo[i].home_us = 1500;
  }
  c.watchdog_ms = 250;
  c.telemetry_period_ms = 50;
  c.flags = 0;
  return c;
}

// Serialises `config` into image[0..kConfigImageSize).
inline bool build_config_image(const proto::DeviceConfig& config, uint8_t* image) {
  image[0] = kConfigMagic0;
  image[1] = kConfigMagic1;
  image[2] = kConfigLayoutVersion;
  proto::ConfigSet msg;
  msg.config = config;
  return proto::encode(msg, 0, image + kConfigImageHeader, kConfigFrameSize) == kConfigFrameSize;
}

// Parses an image; false (and `out` untouched) unless magic, version, frame CRC, layout and
// check_config() all pass.
inline bool parse_config_image(const uint8_t* image, proto::DeviceConfig& out) {
  if (image[0] != kConfigMagic0 || image[1] != kConfigMagic1 || image[2] != kConfigLayoutVersion) {
    return false;
  }
  const uint8_t* f = image + kConfigImageHeader;
  if (f[0] != proto::kStartByte || f[1] != proto::kDeviceConfigWireSize) return false;
  if (!proto::frame_crc_ok(f)) return false;
  proto::Frame frame;
  frame.seq = f[2];
  frame.type = f[3];
  frame.length = f[1];
  for (uint8_t i = 0; i < frame.length; ++i) frame.payload[i] = f[proto::kHeaderSize + i];
  proto::ConfigSet msg;
  if (proto::decode(frame, msg) != proto::DecodeStatus::kOk) return false;
  if (!proto::check_config(msg.config).ok) return false;
  out = msg.config;
  return true;
}

// Loads the stored configuration; returns false and the defaults when it is unusable.
template <class Hal>
bool load_config(Hal& hal, proto::DeviceConfig& out) {
  uint8_t image[kConfigImageSize];
  hal.eeprom_read(kConfigEepromAddress, image, kConfigImageSize);
  if (parse_config_image(image, out)) return true;
  out = default_config();
  return false;
}

// Stores `config` and reads it back; false when the EEPROM did not keep it.
template <class Hal>
bool save_config(Hal& hal, const proto::DeviceConfig& config) {
  uint8_t image[kConfigImageSize];
  if (!build_config_image(config, image)) return false;
  hal.eeprom_write(kConfigEepromAddress, image, kConfigImageSize);
  uint8_t back[kConfigImageSize];
  hal.eeprom_read(kConfigEepromAddress, back, kConfigImageSize);
  for (uint8_t i = 0; i < kConfigImageSize; ++i) {
    if (back[i] != image[i]) return false;
  }
  return true;
}

}  // namespace fw
}  // namespace telearm

#endif
