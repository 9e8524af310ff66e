// Identity the firmware reports in IDENTIFY_REPLY: device name and firmware version. Bump the
// version with every firmware release; the protocol version lives in the codec.
#ifndef TELEARM_FIRMWARE_CORE_FIRMWARE_INFO_HPP
#define TELEARM_FIRMWARE_CORE_FIRMWARE_INFO_HPP

#include <stdint.h>

namespace telearm {
namespace fw {

constexpr char kDeviceName[] = "telearm-fw";
constexpr uint8_t kFirmwareMajor = 0;
constexpr uint8_t kFirmwareMinor = 1;
constexpr uint8_t kFirmwarePatch = 0;

}  // namespace fw
}  // namespace telearm

#endif
