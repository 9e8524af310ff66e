// Protocol v1 messages as typed structs, each with encode() (into a caller buffer, returning the
// frame length or 0 when it does not fit) and decode() (from a CRC-checked Frame, returning a
// DecodeStatus). Decoders accept exactly one byte layout per message (reserved bits zero, enums
// in range, exact lengths), so decode followed by encode reproduces the frame byte for byte.
#ifndef TELEARM_LINK_PROTOCOL_MESSAGES_HPP
#define TELEARM_LINK_PROTOCOL_MESSAGES_HPP

#include <stddef.h>
#include <stdint.h>

#include "telearm/link/protocol/frame.hpp"
#include "telearm/link/protocol/protocol_v1.hpp"

namespace telearm {
namespace protocol {

enum class DecodeStatus : uint8_t {
  kOk = 0,
  kWrongType = 1,  // the frame is another message
  kBadLength = 2,  // payload length does not match the layout (-> NACK kLength)
  kBadValue = 3,   // reserved bits set, enum out of range, count out of range (-> NACK kRange)
};

// ---- host -> device ---------------------------------------------------------------------------

struct Identify {};    // empty; answered with IdentifyReply
struct Heartbeat {};   // empty; feeds the device watchdog, answered with Ack
struct Disarm {};      // empty; stop motion, hold the current pulses
struct Estop {};       // empty; outputs low, latched until Reset
struct Reset {};       // empty; leave kEstop / kLinkLost for kDisarmed (never armed)
struct ConfigGet {};   // empty; answered with ConfigReply

struct Arm {
  uint8_t protocol_version = kProtocolVersion;  // must equal the device's, else NACK kVersion
};

// Targets for servos 0..count-1. Pulses are clamped by the device to its configured limits
// (the ACK's detail byte says which were clamped). speed_us_per_s[i] = 0 means "the configured
// max speed"; a non-zero value can only lower it. Sent as SET_TARGETS (no speeds; 6 servos =
// 20 bytes) or SET_TARGETS_SPEED (has_speed); the count is LEN / 2 or LEN / 4.
struct SetTargets {
  uint8_t count = kServoCount;  // 1..kServoCount
  bool has_speed = false;
  uint16_t target_us[kServoCount] = {};
  uint16_t speed_us_per_s[kServoCount] = {};
};

struct ServoConfig {
  uint16_t min_us = 0;
  uint16_t max_us = 0;
  uint16_t max_speed_us_per_s = 0;  // slew limit of the device's own motion
  uint16_t home_us = 0;             // boot position (held only with kConfigFlagHoldHomeAtBoot)
};

struct DeviceConfig {
  ServoConfig servo[kServoCount];
  uint16_t watchdog_ms = 0;          // no valid frame this long while ARMED -> kLinkLost
  uint16_t telemetry_period_ms = 0;  // 0 = periodic telemetry off
  uint8_t flags = 0;                 // kConfigFlag*
};
constexpr uint8_t kDeviceConfigWireSize = kServoCount * 8 + 2 + 2 + 1;

struct ConfigSet {
  DeviceConfig config;
};

// ---- device -> host ---------------------------------------------------------------------------

struct ServoLimits {
  uint16_t min_us = 0;
  uint16_t max_us = 0;
};

struct IdentifyReply {
  uint8_t req_seq = 0;  // SEQ of the IDENTIFY answered (0 when answering a legacy 0xFE)
  uint8_t protocol_version = kProtocolVersion;
  uint8_t fw_major = 0;
  uint8_t fw_minor = 0;
  uint8_t fw_patch = 0;
  uint8_t servo_count = kServoCount;        // channels actually wired, <= kServoCount
  char name[kDeviceNameSize] = {};          // NUL-padded ASCII
  ServoLimits limits[kServoCount];
};

struct Ack {
  uint8_t acked_seq = 0;
  uint8_t acked_type = 0;  // MsgType of the acknowledged frame, raw
  uint8_t detail = 0;      // SET_TARGETS: bit i set = servo i's target was clamped
};

struct Nack {
  uint8_t acked_seq = 0;
  uint8_t acked_type = 0;  // raw, since the refused type may be unknown
  NackReason reason = NackReason::kUnknownType;
  uint8_t detail = 0;      // reason-specific: servo index for kRange, DeviceState for kState
};

struct ServoTelemetry {
  uint16_t commanded_us = 0;  // target after clamping
  uint16_t current_us = 0;    // the pulse being emitted (or held, if outputs are off)
};

struct Telemetry {
  DeviceState state = DeviceState::kDisarmed;
  uint8_t flags = 0;  // kTelemetryFlag*
  ServoTelemetry servo[kServoCount];
  uint32_t good_frames = 0;
  uint32_t crc_errors = 0;
  uint32_t framing_errors = 0;  // LEN too large, truncated, junk runs, UART framing errors
  uint32_t overruns = 0;        // RX ring full or UART data overrun
  uint16_t loop_time_max_us = 0;  // worst main-loop iteration since the previous TELEMETRY
  uint32_t uptime_ms = 0;
  uint16_t rx_age_ms = 0;       // since the last valid frame, saturating at 65535
};

struct ConfigReply {
  uint8_t req_seq = 0;
  DeviceConfig config;
};

// Leader firmware only: the six potentiometers' latest ADC conversions (10-bit, 0..1023 against
// AVcc), sent every kLeaderSamplePeriodMs while the host talks. sample_seq counts samples since
// boot (wraps), so the host sees lost ones; uptime_ms is the device clock when it was taken.
struct LeaderSample {
  uint16_t sample_seq = 0;
  uint16_t counts[kLeaderChannelCount] = {};
  uint32_t uptime_ms = 0;
};
constexpr uint8_t kLeaderSampleWireSize = 2 + kLeaderChannelCount * 2 + 4;

// ---- validation shared by both ends -----------------------------------------------------------

// Why a configuration is refused; kOk when the device may store it.
struct ConfigCheck {
  bool ok = true;
  uint8_t servo = 0xFF;  // offending servo, 0xFF when the problem is not per-servo
};

inline ConfigCheck check_config(const DeviceConfig& c) {
  ConfigCheck r;
  for (uint8_t i = 0; i < kServoCount; ++i) {
    const ServoConfig& s = c.servo[i];
    if (s.min_us < kPulseAbsMinUs || s.max_us > kPulseAbsMaxUs || s.min_us > s.max_us ||
        s.home_us < s.min_us || s.home_us > s.max_us || s.max_speed_us_per_s == 0) {
      r.ok = false;
      r.servo = i;
      return r;
    }
  }
  if (c.watchdog_ms < kWatchdogMinMs || c.watchdog_ms > kWatchdogMaxMs ||
      (c.telemetry_period_ms != 0 && c.telemetry_period_ms < kTelemetryMinPeriodMs) ||
      (c.flags & ~kConfigFlagsKnown) != 0) {
    r.ok = false;
  }
  return r;
}

// ---- encode -----------------------------------------------------------------------------------

namespace detail {

inline size_t encode_empty(MsgType type, uint8_t seq, uint8_t* out, size_t capacity) {
  FrameWriter w(out, capacity, seq, type);
  return w.finish();
}

inline void write_config(FrameWriter& w, const DeviceConfig& c) {
  for (uint8_t i = 0; i < kServoCount; ++i) {
    w.u16(c.servo[i].min_us);
    w.u16(c.servo[i].max_us);
    w.u16(c.servo[i].max_speed_us_per_s);
    w.u16(c.servo[i].home_us);
  }
  w.u16(c.watchdog_ms);
  w.u16(c.telemetry_period_ms);
  w.u8(c.flags);
}

inline void read_config(PayloadReader& r, DeviceConfig& c) {
  for (uint8_t i = 0; i < kServoCount; ++i) {
    c.servo[i].min_us = r.u16();
    c.servo[i].max_us = r.u16();
    c.servo[i].max_speed_us_per_s = r.u16();
    c.servo[i].home_us = r.u16();
  }
  c.watchdog_ms = r.u16();
  c.telemetry_period_ms = r.u16();
  c.flags = r.u8();
}

inline DecodeStatus check_header(const Frame& f, MsgType type, uint8_t length) {
  if (f.type != static_cast<uint8_t>(type)) return DecodeStatus::kWrongType;
  if (f.length != length) return DecodeStatus::kBadLength;
  return DecodeStatus::kOk;
}

}  // namespace detail

inline size_t encode(const Identify&, uint8_t seq, uint8_t* out, size_t capacity) {
  return detail::encode_empty(MsgType::kIdentify, seq, out, capacity);
}
inline size_t encode(const Heartbeat&, uint8_t seq, uint8_t* out, size_t capacity) {
  return detail::encode_empty(MsgType::kHeartbeat, seq, out, capacity);
}
inline size_t encode(const Disarm&, uint8_t seq, uint8_t* out, size_t capacity) {
  return detail::encode_empty(MsgType::kDisarm, seq, out, capacity);
}
inline size_t encode(const Estop&, uint8_t seq, uint8_t* out, size_t capacity) {
  return detail::encode_empty(MsgType::kEstop, seq, out, capacity);
}
inline size_t encode(const Reset&, uint8_t seq, uint8_t* out, size_t capacity) {
  return detail::encode_empty(MsgType::kReset, seq, out, capacity);
}
inline size_t encode(const ConfigGet&, uint8_t seq, uint8_t* out, size_t capacity) {
  return detail::encode_empty(MsgType::kConfigGet, seq, out, capacity);
}

inline size_t encode(const Arm& m, uint8_t seq, uint8_t* out, size_t capacity) {
  FrameWriter w(out, capacity, seq, MsgType::kArm);
  w.u8(m.protocol_version);
  return w.finish();
}

// 6 servos without speeds: 8 + 12 = 20 bytes on the wire (with speeds: 32).
inline size_t encode(const SetTargets& m, uint8_t seq, uint8_t* out, size_t capacity) {
  if (m.count == 0 || m.count > kServoCount) return 0;
  FrameWriter w(out, capacity, seq, m.has_speed ? MsgType::kSetTargetsSpeed : MsgType::kSetTargets);
  for (uint8_t i = 0; i < m.count; ++i) w.u16(m.target_us[i]);
  if (m.has_speed) {
    for (uint8_t i = 0; i < m.count; ++i) w.u16(m.speed_us_per_s[i]);
  }
  return w.finish();
}

inline size_t encode(const ConfigSet& m, uint8_t seq, uint8_t* out, size_t capacity) {
  FrameWriter w(out, capacity, seq, MsgType::kConfigSet);
  detail::write_config(w, m.config);
  return w.finish();
}

inline size_t encode(const IdentifyReply& m, uint8_t seq, uint8_t* out, size_t capacity) {
  if (m.servo_count > kServoCount) return 0;
  FrameWriter w(out, capacity, seq, MsgType::kIdentifyReply);
  w.u8(m.req_seq);
  w.u8(m.protocol_version);
  w.u8(m.fw_major);
  w.u8(m.fw_minor);
  w.u8(m.fw_patch);
  w.u8(m.servo_count);
  for (uint8_t i = 0; i < kDeviceNameSize; ++i) w.u8(static_cast<uint8_t>(m.name[i]));
  for (uint8_t i = 0; i < kServoCount; ++i) {
    w.u16(m.limits[i].min_us);
    w.u16(m.limits[i].max_us);
  }
  return w.finish();
}

inline size_t encode(const Ack& m, uint8_t seq, uint8_t* out, size_t capacity) {
  FrameWriter w(out, capacity, seq, MsgType::kAck);
  w.u8(m.acked_seq);
  w.u8(m.acked_type);
  w.u8(m.detail);
  return w.finish();
}

inline size_t encode(const Nack& m, uint8_t seq, uint8_t* out, size_t capacity) {
  FrameWriter w(out, capacity, seq, MsgType::kNack);
  w.u8(m.acked_seq);
  w.u8(m.acked_type);
  w.u8(static_cast<uint8_t>(m.reason));
  w.u8(m.detail);
  return w.finish();
}

inline size_t encode(const Telemetry& m, uint8_t seq, uint8_t* out, size_t capacity) {
  FrameWriter w(out, capacity, seq, MsgType::kTelemetry);
  w.u8(static_cast<uint8_t>(m.state));
  w.u8(m.flags);
  for (uint8_t i = 0; i < kServoCount; ++i) {
    w.u16(m.servo[i].commanded_us);
    w.u16(m.servo[i].current_us);
  }
  w.u32(m.good_frames);
  w.u32(m.crc_errors);
  w.u32(m.framing_errors);
  w.u32(m.overruns);
  w.u16(m.loop_time_max_us);
  w.u32(m.uptime_ms);
  w.u16(m.rx_age_ms);
  return w.finish();
}

inline size_t encode(const ConfigReply& m, uint8_t seq, uint8_t* out, size_t capacity) {
  FrameWriter w(out, capacity, seq, MsgType::kConfigReply);
  w.u8(m.req_seq);
  detail::write_config(w, m.config);
  return w.finish();
}

// 18 + 8 = 26 bytes on the wire: 200 a second use 45 % of 115200 baud.
inline size_t encode(const LeaderSample& m, uint8_t seq, uint8_t* out, size_t capacity) {
  for (uint8_t i = 0; i < kLeaderChannelCount; ++i) {
    if (m.counts[i] > kLeaderAdcMaxCounts) return 0;
  }
  FrameWriter w(out, capacity, seq, MsgType::kLeaderSample);
  w.u16(m.sample_seq);
  for (uint8_t i = 0; i < kLeaderChannelCount; ++i) w.u16(m.counts[i]);
  w.u32(m.uptime_ms);
  return w.finish();
}

// ---- decode -----------------------------------------------------------------------------------

inline DecodeStatus decode(const Frame& f, Identify&) {
  return detail::check_header(f, MsgType::kIdentify, 0);
}
inline DecodeStatus decode(const Frame& f, Heartbeat&) {
  return detail::check_header(f, MsgType::kHeartbeat, 0);
}
inline DecodeStatus decode(const Frame& f, Disarm&) {
  return detail::check_header(f, MsgType::kDisarm, 0);
}
inline DecodeStatus decode(const Frame& f, Estop&) {
  return detail::check_header(f, MsgType::kEstop, 0);
}
inline DecodeStatus decode(const Frame& f, Reset&) {
  return detail::check_header(f, MsgType::kReset, 0);
}
inline DecodeStatus decode(const Frame& f, ConfigGet&) {
  return detail::check_header(f, MsgType::kConfigGet, 0);
}

inline DecodeStatus decode(const Frame& f, Arm& m) {
  const DecodeStatus s = detail::check_header(f, MsgType::kArm, 1);
  if (s != DecodeStatus::kOk) return s;
  m.protocol_version = f.payload[0];
  return DecodeStatus::kOk;
}

inline DecodeStatus decode(const Frame& f, SetTargets& m) {
  bool has_speed;
  if (f.type == static_cast<uint8_t>(MsgType::kSetTargets)) {
    has_speed = false;
  } else if (f.type == static_cast<uint8_t>(MsgType::kSetTargetsSpeed)) {
    has_speed = true;
  } else {
    return DecodeStatus::kWrongType;
  }
  const uint8_t bytes_per_servo = has_speed ? 4 : 2;
  if (f.length == 0 || f.length % bytes_per_servo != 0 ||
      f.length / bytes_per_servo > kServoCount) {
    return DecodeStatus::kBadLength;
  }
  const uint8_t count = static_cast<uint8_t>(f.length / bytes_per_servo);
  PayloadReader r(f);
  SetTargets out;
  out.count = count;
  out.has_speed = has_speed;
  for (uint8_t i = 0; i < count; ++i) out.target_us[i] = r.u16();
  if (has_speed) {
    for (uint8_t i = 0; i < count; ++i) out.speed_us_per_s[i] = r.u16();
  }
  if (!r.ok() || !r.at_end()) return DecodeStatus::kBadLength;
  m = out;
  return DecodeStatus::kOk;
}

inline DecodeStatus decode(const Frame& f, ConfigSet& m) {
  const DecodeStatus s = detail::check_header(f, MsgType::kConfigSet, kDeviceConfigWireSize);
  if (s != DecodeStatus::kOk) return s;
  PayloadReader r(f);
  detail::read_config(r, m.config);
  return r.ok() && r.at_end() ? DecodeStatus::kOk : DecodeStatus::kBadLength;
}

inline DecodeStatus decode(const Frame& f, IdentifyReply& m) {
  const DecodeStatus s =
      detail::check_header(f, MsgType::kIdentifyReply, 6 + kDeviceNameSize + kServoCount * 4);
  if (s != DecodeStatus::kOk) return s;
  PayloadReader r(f);
  IdentifyReply out;
  out.req_seq = r.u8();
  out.protocol_version = r.u8();
  out.fw_major = r.u8();
  out.fw_minor = r.u8();
  out.fw_patch = r.u8();
  out.servo_count = r.u8();
  for (uint8_t i = 0; i < kDeviceNameSize; ++i) out.name[i] = static_cast<char>(r.u8());
  for (uint8_t i = 0; i < kServoCount; ++i) {
    out.limits[i].min_us = r.u16();
    out.limits[i].max_us = r.u16();
  }
  if (!r.ok() || !r.at_end()) return DecodeStatus::kBadLength;
  if (out.servo_count > kServoCount) return DecodeStatus::kBadValue;
  m = out;
  return DecodeStatus::kOk;
}

inline DecodeStatus decode(const Frame& f, Ack& m) {
  const DecodeStatus s = detail::check_header(f, MsgType::kAck, 3);
  if (s != DecodeStatus::kOk) return s;
  m.acked_seq = f.payload[0];
  m.acked_type = f.payload[1];
  m.detail = f.payload[2];
  return DecodeStatus::kOk;
}

inline DecodeStatus decode(const Frame& f, Nack& m) {
  const DecodeStatus s = detail::check_header(f, MsgType::kNack, 4);
  if (s != DecodeStatus::kOk) return s;
  const uint8_t reason = f.payload[2];
  if (reason < static_cast<uint8_t>(NackReason::kCrc) ||
      reason > static_cast<uint8_t>(NackReason::kStorage)) {
    return DecodeStatus::kBadValue;
  }
  m.acked_seq = f.payload[0];
  m.acked_type = f.payload[1];
  m.reason = static_cast<NackReason>(reason);
  m.detail = f.payload[3];
  return DecodeStatus::kOk;
}

constexpr uint8_t kTelemetryWireSize = 2 + kServoCount * 4 + 4 * 4 + 2 + 4 + 2;

inline DecodeStatus decode(const Frame& f, Telemetry& m) {
  const DecodeStatus s = detail::check_header(f, MsgType::kTelemetry, kTelemetryWireSize);
  if (s != DecodeStatus::kOk) return s;
  PayloadReader r(f);
  Telemetry out;
  const uint8_t state = r.u8();
  if (state >= kDeviceStateCount) return DecodeStatus::kBadValue;
  out.state = static_cast<DeviceState>(state);
  out.flags = r.u8();
  for (uint8_t i = 0; i < kServoCount; ++i) {
    out.servo[i].commanded_us = r.u16();
    out.servo[i].current_us = r.u16();
  }
  out.good_frames = r.u32();
  out.crc_errors = r.u32();
  out.framing_errors = r.u32();
  out.overruns = r.u32();
  out.loop_time_max_us = r.u16();
  out.uptime_ms = r.u32();
  out.rx_age_ms = r.u16();
  if (!r.ok() || !r.at_end()) return DecodeStatus::kBadLength;
  m = out;
  return DecodeStatus::kOk;
}

inline DecodeStatus decode(const Frame& f, ConfigReply& m) {
  const DecodeStatus s =
      detail::check_header(f, MsgType::kConfigReply, static_cast<uint8_t>(1 + kDeviceConfigWireSize));
  if (s != DecodeStatus::kOk) return s;
  PayloadReader r(f);
  ConfigReply out;
  out.req_seq = r.u8();
  detail::read_config(r, out.config);
  if (!r.ok() || !r.at_end()) return DecodeStatus::kBadLength;
  m = out;
  return DecodeStatus::kOk;
}

inline DecodeStatus decode(const Frame& f, LeaderSample& m) {
  const DecodeStatus s = detail::check_header(f, MsgType::kLeaderSample, kLeaderSampleWireSize);
  if (s != DecodeStatus::kOk) return s;
  PayloadReader r(f);
  LeaderSample out;
  out.sample_seq = r.u16();
  for (uint8_t i = 0; i < kLeaderChannelCount; ++i) out.counts[i] = r.u16();
  out.uptime_ms = r.u32();
  if (!r.ok() || !r.at_end()) return DecodeStatus::kBadLength;
  // A 10-bit converter: the six high bits of every count are reserved (zero).
  for (uint8_t i = 0; i < kLeaderChannelCount; ++i) {
    if (out.counts[i] > kLeaderAdcMaxCounts) return DecodeStatus::kBadValue;
  }
  m = out;
  return DecodeStatus::kOk;
}

// The NACK reason a device sends for a frame whose decode failed.
inline NackReason nack_reason_for(DecodeStatus s) {
  return s == DecodeStatus::kBadLength ? NackReason::kLength : NackReason::kRange;
}

}  // namespace protocol
}  // namespace telearm

#endif
