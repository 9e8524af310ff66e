// Protocol v1 constants and enums shared by the station and the firmware: frame geometry,
// message types, device states, NACK reasons. docs/protocol.md is the normative description;
// every number here appears there. C++14, no STL: this header is also compiled by avr-gcc 5.4.
#ifndef TELEARM_LINK_PROTOCOL_PROTOCOL_V1_HPP
#define TELEARM_LINK_PROTOCOL_PROTOCOL_V1_HPP

#include <stddef.h>
#include <stdint.h>

#if __cplusplus >= 201703L
#define TELEARM_NODISCARD [[nodiscard]]
#else
#define TELEARM_NODISCARD __attribute__((warn_unused_result))
#endif

namespace telearm {
namespace protocol {

// Bumped on any incompatible change of framing or payload layout. ARM carries the host's value
// and the device refuses to arm on a mismatch (NACK kVersion), so a host speaking another
// version can identify the device but never move it.
constexpr uint8_t kProtocolVersion = 1;

// Frame: SOF | LEN | SEQ | TYPE | PAYLOAD[LEN] | CRC-32C (LE) over LEN..PAYLOAD.
constexpr uint8_t kStartByte = 0xA5;
constexpr uint8_t kHeaderSize = 4;   // SOF, LEN, SEQ, TYPE
constexpr uint8_t kCrcSize = 4;
constexpr uint8_t kFrameOverhead = kHeaderSize + kCrcSize;
constexpr uint8_t kMaxPayload = 64;  // bounds every buffer; LEN > kMaxPayload is a framing error
constexpr uint8_t kMaxFrameSize = kMaxPayload + kFrameOverhead;

// The thesis host's "say who you are" byte (BotProtocol v0.2). Outside a frame the firmware
// answers it with an IDENTIFY_REPLY, so one probe tells a v1 device from a thesis controller.
constexpr uint8_t kLegacyWhoAreYou = 0xFE;

// Protocol v1 describes exactly six servo channels (base, shoulder, elbow, wrist pitch, wrist
// roll, gripper); SET_TARGETS may address the first 1..6 of them.
constexpr uint8_t kServoCount = 6;
constexpr uint8_t kDeviceNameSize = 16;  // NUL-padded ASCII, not necessarily NUL-terminated

// Absolute pulse bounds any configuration must respect (hobby servos: ~500..2500 us).
constexpr uint16_t kPulseAbsMinUs = 400;
constexpr uint16_t kPulseAbsMaxUs = 2600;
constexpr uint16_t kWatchdogMinMs = 20;
constexpr uint16_t kWatchdogMaxMs = 10000;
constexpr uint16_t kTelemetryMinPeriodMs = 10;  // 0 = periodic telemetry off

enum class MsgType : uint8_t {
  // host -> device
  kIdentify = 0x01,
  kHeartbeat = 0x02,
  kSetTargets = 0x03,       // payload: target_us u16 x N (N = LEN / 2)
  kArm = 0x04,
  kDisarm = 0x05,
  kEstop = 0x06,
  kReset = 0x07,
  kConfigGet = 0x08,
  kConfigSet = 0x09,
  kSetTargetsSpeed = 0x0A,  // payload: target_us u16 x N, then speed_us_per_s u16 x N (N = LEN / 4)
  // device -> host
  kIdentifyReply = 0x81,
  kAck = 0x82,
  kNack = 0x83,
  kTelemetry = 0x84,
  kConfigReply = 0x85,
  kLeaderSample = 0x86,  // leader firmware only (name "telearm-leader"): 6 ADC counts, 200 Hz
};

enum class DeviceState : uint8_t {
  kDisarmed = 0,  // idle: no motion; outputs off (boot) or holding the last pulse
  kArmed = 1,     // SET_TARGETS accepted, rate-limited motion toward the targets
  kLinkLost = 2,  // watchdog expired while armed: holding; only ARM (or DISARM/RESET) leaves it
  kEstop = 3,     // outputs low; latched until RESET, which leads to kDisarmed
};
constexpr uint8_t kDeviceStateCount = 4;

enum class NackReason : uint8_t {
  kCrc = 1,          // reserved: the device counts CRC failures but never answers them (see doc)
  kLength = 2,       // payload length wrong for the message type
  kRange = 3,        // a field outside its allowed range (e.g. CONFIG_SET min > max)
  kState = 4,        // not allowed in the current state (e.g. SET_TARGETS while not ARMED)
  kVersion = 5,      // ARM with a protocol version other than kProtocolVersion
  kUnknownType = 6,  // TYPE not a host -> device message
  kStorage = 7,      // EEPROM write did not read back
};

// TELEMETRY flags byte.
constexpr uint8_t kTelemetryFlagOutputsOn = 0x01;       // servo pulses are being emitted
constexpr uint8_t kTelemetryFlagConfigDefaults = 0x02;  // EEPROM CRC/validation failed at boot
constexpr uint8_t kTelemetryFlagWatchdogReset = 0x04;   // last reset came from the AVR WDT

// CONFIG flags byte.
constexpr uint8_t kConfigFlagHoldHomeAtBoot = 0x01;  // emit home pulses at boot (else outputs off)
constexpr uint8_t kConfigFlagsKnown = kConfigFlagHoldHomeAtBoot;

// Leader firmware (telearm_fw_leader): six potentiometers on ADC0..ADC5, 10-bit counts against
// AVcc, streamed as LEADER_SAMPLE every kLeaderSamplePeriodMs while the host is talking.
constexpr uint8_t kLeaderChannelCount = 6;
constexpr uint16_t kLeaderAdcMaxCounts = 1023;
constexpr uint8_t kLeaderSamplePeriodMs = 5;  // 200 Hz


}  // namespace protocol
}  // namespace telearm

#endif
