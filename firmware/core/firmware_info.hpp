// Identity the firmware reports in IDENTIFY_REPLY: device name and firmware version. Bump the
// version with every firmware release; the protocol version lives in the codec.
#ifndef TELEARM_FIRMWARE_CORE_FIRMWARE_INFO_HPP
#define TELEARM_FIRMWARE_CORE_FIRMWARE_INFO_HPP

#include <stdint.h>

namespace telearm {
namespace fw {

// The leader build (telearm_fw_leader, -DTELEARM_FW_LEADER=1) names itself so a host can tell
// a leader arm from a follower before it sends anything that moves.
#if defined(TELEARM_FW_LEADER) && TELEARM_FW_LEADER
constexpr char kDeviceName[] = "telearm-leader";
#else
constexpr char kDeviceName[] = "telearm-fw";
#endif
constexpr uint8_t kFirmwareMajor = 0;
constexpr uint8_t kFirmwareMinor = 1;
constexpr uint8_t kFirmwarePatch = 0;

}  // namespace fw
}  // namespace telearm

#endif
