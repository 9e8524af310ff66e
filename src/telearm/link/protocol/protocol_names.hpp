// Printable names of the protocol v1 enums, for host logs and error messages ("NACK state
// (device is ESTOP) for SET_TARGETS seq 12"). Plain const char* so the header stays C++14 and
// STL-free; the firmware never calls these, so no string ends up in its RAM.
#ifndef TELEARM_LINK_PROTOCOL_PROTOCOL_NAMES_HPP
#define TELEARM_LINK_PROTOCOL_PROTOCOL_NAMES_HPP

#include <stdint.h>

#include "telearm/link/protocol/frame_parser.hpp"
#include "telearm/link/protocol/messages.hpp"
#include "telearm/link/protocol/protocol_v1.hpp"

namespace telearm {
namespace protocol {

// Raw type byte, since a received frame may carry an unknown one ("unknown").
inline const char* msg_type_name(uint8_t type) {
  switch (static_cast<MsgType>(type)) {
    case MsgType::kIdentify: return "IDENTIFY";
    case MsgType::kHeartbeat: return "HEARTBEAT";
    case MsgType::kSetTargets: return "SET_TARGETS";
    case MsgType::kArm: return "ARM";
    case MsgType::kDisarm: return "DISARM";
    case MsgType::kEstop: return "ESTOP";
    case MsgType::kReset: return "RESET";
    case MsgType::kConfigGet: return "CONFIG_GET";
    case MsgType::kConfigSet: return "CONFIG_SET";
    case MsgType::kSetTargetsSpeed: return "SET_TARGETS_SPEED";
    case MsgType::kIdentifyReply: return "IDENTIFY_REPLY";
    case MsgType::kAck: return "ACK";
    case MsgType::kNack: return "NACK";
    case MsgType::kTelemetry: return "TELEMETRY";
    case MsgType::kConfigReply: return "CONFIG_REPLY";
    case MsgType::kLeaderSample: return "LEADER_SAMPLE";
  }
  return "unknown";
}

inline const char* device_state_name(DeviceState s) {
  switch (s) {
    case DeviceState::kDisarmed: return "DISARMED";
    case DeviceState::kArmed: return "ARMED";
    case DeviceState::kLinkLost: return "LINK_LOST";
    case DeviceState::kEstop: return "ESTOP";
  }
  return "unknown";
}

inline const char* nack_reason_name(NackReason r) {
  switch (r) {
    case NackReason::kCrc: return "crc";
    case NackReason::kLength: return "length";
    case NackReason::kRange: return "range";
    case NackReason::kState: return "state";
    case NackReason::kVersion: return "version";
    case NackReason::kUnknownType: return "unknown type";
    case NackReason::kStorage: return "storage";
  }
  return "unknown";
}

inline const char* parse_status_name(ParseStatus s) {
  switch (s) {
    case ParseStatus::kNeedMore: return "need more";
    case ParseStatus::kFrame: return "frame";
    case ParseStatus::kCrcError: return "crc error";
    case ParseStatus::kLengthError: return "length error";
    case ParseStatus::kTruncated: return "truncated";
    case ParseStatus::kDiscarded: return "discarded";
  }
  return "unknown";
}

inline const char* decode_status_name(DecodeStatus s) {
  switch (s) {
    case DecodeStatus::kOk: return "ok";
    case DecodeStatus::kWrongType: return "wrong type";
    case DecodeStatus::kBadLength: return "bad length";
    case DecodeStatus::kBadValue: return "bad value";
  }
  return "unknown";
}

}  // namespace protocol
}  // namespace telearm

#endif
