// Typed protocol v1 messages: field-by-field round trips for every type, the known-answer bytes
// of docs/protocol.md, size limits, capacity handling, and rejection of non-canonical payloads.
#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <vector>

#include "telearm/link/protocol/protocol.hpp"
#include "unit/link/sample_frames.hpp"

namespace proto = telearm::protocol;
using telearm::testing::encode_to_vector;
using telearm::testing::sample_frames;

namespace {

// Parses a byte vector that must hold exactly one frame.
proto::Frame parse_one(const std::vector<uint8_t>& bytes) {
  proto::FrameParser p;
  proto::Frame f;
  int frames = 0;
  for (size_t i = 0; i < bytes.size(); ++i) {
    if (p.feed(bytes[i]) == proto::ParseStatus::kFrame) {
      EXPECT_EQ(i + 1, bytes.size()) << "frame ended early";
      f = p.frame();
      ++frames;
    }
  }
  EXPECT_EQ(frames, 1);
  return f;
}

template <class Msg>
Msg round_trip(const Msg& in, uint8_t seq) {
  const auto bytes = encode_to_vector(in, seq);
  EXPECT_FALSE(bytes.empty());
  const proto::Frame f = parse_one(bytes);
  EXPECT_EQ(f.seq, seq);
  Msg out{};
  EXPECT_EQ(proto::decode(f, out), proto::DecodeStatus::kOk);
  // Canonical: re-encoding the decoded message gives the same bytes.
  EXPECT_EQ(encode_to_vector(out, seq), bytes);
  return out;
}

void expect_config_eq(const proto::DeviceConfig& a, const proto::DeviceConfig& b) {
  for (int i = 0; i < proto::kServoCount; ++i) {
    EXPECT_EQ(a.servo[i].min_us, b.servo[i].min_us) << i;
    EXPECT_EQ(a.servo[i].max_us, b.servo[i].max_us) << i;
    EXPECT_EQ(a.servo[i].max_speed_us_per_s, b.servo[i].max_speed_us_per_s) << i;
    EXPECT_EQ(a.servo[i].home_us, b.servo[i].home_us) << i;
  }
  EXPECT_EQ(a.watchdog_ms, b.watchdog_ms);
  EXPECT_EQ(a.telemetry_period_ms, b.telemetry_period_ms);
  EXPECT_EQ(a.flags, b.flags);
}

}  // namespace

TEST(Messages, KnownAnswerSetTargetsFrame) {
  // The worked examples of docs/protocol.md, CRC-32C computed independently (Python, bitwise).
  proto::SetTargets m;
  const uint16_t t[] = {1500, 1000, 2000, 1250, 1750, 1500};
  for (int i = 0; i < 6; ++i) m.target_us[i] = t[i];
  const std::vector<uint8_t> expected = {0xA5, 0x0C, 0x10, 0x03, 0xDC, 0x05, 0xE8, 0x03, 0xD0, 0x07,
                                         0xE2, 0x04, 0xD6, 0x06, 0xDC, 0x05, 0x21, 0xF5, 0x66, 0x02};
  EXPECT_EQ(encode_to_vector(m, 0x10), expected);
  EXPECT_EQ(encode_to_vector(proto::Heartbeat{}, 0x05),
            (std::vector<uint8_t>{0xA5, 0x00, 0x05, 0x02, 0x26, 0x2A, 0x77, 0xDC}));
  EXPECT_EQ(encode_to_vector(proto::Arm{}, 0x2A),
            (std::vector<uint8_t>{0xA5, 0x01, 0x2A, 0x04, 0x01, 0x7C, 0x94, 0xB9, 0xBF}));
}

TEST(Messages, SixServoSetTargetsFitsTwentyBytes) {
  proto::SetTargets m;
  EXPECT_EQ(encode_to_vector(m, 0).size(), 20u);
  m.has_speed = true;
  EXPECT_EQ(encode_to_vector(m, 0).size(), 32u);
}

TEST(Messages, EmptyMessagesRoundTrip) {
  round_trip(proto::Identify{}, 1);
  round_trip(proto::Heartbeat{}, 2);
  round_trip(proto::Disarm{}, 3);
  round_trip(proto::Estop{}, 4);
  round_trip(proto::Reset{}, 5);
  round_trip(proto::ConfigGet{}, 6);
}

TEST(Messages, ArmRoundTrip) {
  proto::Arm a;
  a.protocol_version = 7;
  EXPECT_EQ(round_trip(a, 200).protocol_version, 7);
}

TEST(Messages, SetTargetsRoundTripEveryCountWithAndWithoutSpeed) {
  std::mt19937 rng(1);
  for (uint8_t count = 1; count <= proto::kServoCount; ++count) {
    for (bool speed : {false, true}) {
      proto::SetTargets m;
      m.count = count;
      m.has_speed = speed;
      for (int i = 0; i < count; ++i) {
        m.target_us[i] = static_cast<uint16_t>(rng());
        if (speed) m.speed_us_per_s[i] = static_cast<uint16_t>(rng());
      }
      const proto::SetTargets out = round_trip(m, count);
      EXPECT_EQ(out.count, count);
      EXPECT_EQ(out.has_speed, speed);
      for (int i = 0; i < count; ++i) {
        EXPECT_EQ(out.target_us[i], m.target_us[i]);
        EXPECT_EQ(out.speed_us_per_s[i], speed ? m.speed_us_per_s[i] : 0);
      }
      EXPECT_EQ(encode_to_vector(m, 0).size(), proto::kFrameOverhead + count * (speed ? 4u : 2u));
    }
  }
}

TEST(Messages, ConfigSetAndReplyRoundTrip) {
  std::mt19937 rng(2);
  proto::ConfigSet cs;
  cs.config = telearm::testing::random_config(rng);
  expect_config_eq(round_trip(cs, 9).config, cs.config);
  proto::ConfigReply cr;
  cr.req_seq = 77;
  cr.config = telearm::testing::random_config(rng);
  const auto out = round_trip(cr, 10);
  EXPECT_EQ(out.req_seq, 77);
  expect_config_eq(out.config, cr.config);
}

TEST(Messages, IdentifyReplyRoundTrip) {
  proto::IdentifyReply m;
  m.req_seq = 3;
  m.fw_major = 1;
  m.fw_minor = 2;
  m.fw_patch = 3;
  m.servo_count = 5;
  const char name[] = "0123456789abcdef";  // exactly 16: no terminator on the wire
  for (int i = 0; i < 16; ++i) m.name[i] = name[i];
  for (int i = 0; i < 6; ++i) m.limits[i] = {static_cast<uint16_t>(500 + i), static_cast<uint16_t>(2500 - i)};
  const auto out = round_trip(m, 11);
  EXPECT_EQ(out.req_seq, 3);
  EXPECT_EQ(out.protocol_version, proto::kProtocolVersion);
  EXPECT_EQ(out.fw_minor, 2);
  EXPECT_EQ(out.servo_count, 5);
  for (int i = 0; i < 16; ++i) EXPECT_EQ(out.name[i], name[i]);
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(out.limits[i].min_us, 500 + i);
    EXPECT_EQ(out.limits[i].max_us, 2500 - i);
  }
}

TEST(Messages, LeaderSampleRoundTrip) {
  proto::LeaderSample m;
  m.sample_seq = 0xBEEF;
  const uint16_t counts[6] = {0, 1, 511, 512, 1022, 1023};  // both ends of the 10-bit range
  for (int i = 0; i < 6; ++i) m.counts[i] = counts[i];
  m.uptime_ms = 0x12345678u;
  const auto bytes = encode_to_vector(m, 0x33);
  // Layout by hand: 18-byte payload, little-endian, counter first and uptime last.
  ASSERT_EQ(bytes.size(), 26u);
  EXPECT_EQ(bytes[1], 18);
  EXPECT_EQ(bytes[3], 0x86);
  EXPECT_EQ(bytes[4], 0xEF);
  EXPECT_EQ(bytes[5], 0xBE);
  EXPECT_EQ(bytes[10], 0xFF);  // counts[2] = 511 = 0x01FF at offset 4 + 2 + 2 * 2
  EXPECT_EQ(bytes[11], 0x01);
  EXPECT_EQ(bytes[18], 0x78);
  EXPECT_EQ(bytes[21], 0x12);
  const auto out = round_trip(m, 0x33);
  EXPECT_EQ(out.sample_seq, 0xBEEF);
  for (int i = 0; i < 6; ++i) EXPECT_EQ(out.counts[i], counts[i]) << i;
  EXPECT_EQ(out.uptime_ms, 0x12345678u);
}

TEST(Messages, LeaderSampleRefusesCountsAbove10Bits) {
  proto::LeaderSample m;
  m.counts[2] = 1024;
  EXPECT_TRUE(encode_to_vector(m, 1).empty());  // the encoder never writes one
  // A frame with a high bit set (valid CRC) decodes as kBadValue, a short one as kBadLength.
  proto::Frame f;
  f.type = static_cast<uint8_t>(proto::MsgType::kLeaderSample);
  f.length = proto::kLeaderSampleWireSize;
  for (auto& b : f.payload) b = 0;
  f.payload[2 + 2 * 2 + 1] = 0x04;  // counts[2] = 0x0400
  proto::LeaderSample out;
  EXPECT_EQ(proto::decode(f, out), proto::DecodeStatus::kBadValue);
  f.payload[2 + 2 * 2 + 1] = 0x03;  // 0x0300 = 768: fine
  EXPECT_EQ(proto::decode(f, out), proto::DecodeStatus::kOk);
  EXPECT_EQ(out.counts[2], 768);
  f.length = proto::kLeaderSampleWireSize - 1;
  EXPECT_EQ(proto::decode(f, out), proto::DecodeStatus::kBadLength);
}

TEST(Messages, AckNackRoundTrip) {
  const auto ack = round_trip(proto::Ack{42, 0x03, 0x21}, 12);
  EXPECT_EQ(ack.acked_seq, 42);
  EXPECT_EQ(ack.acked_type, 0x03);
  EXPECT_EQ(ack.detail, 0x21);
  for (uint8_t r = 1; r <= 7; ++r) {
    const auto nack = round_trip(proto::Nack{9, 0x55, static_cast<proto::NackReason>(r), 4}, 13);
    EXPECT_EQ(nack.acked_seq, 9);
    EXPECT_EQ(nack.acked_type, 0x55);
    EXPECT_EQ(static_cast<int>(nack.reason), r);
    EXPECT_EQ(nack.detail, 4);
  }
}

TEST(Messages, TelemetryRoundTrip) {
  std::mt19937 rng(3);
  proto::Telemetry t;
  t.state = proto::DeviceState::kEstop;
  t.flags = 0x05;
  for (auto& s : t.servo) {
    s.commanded_us = static_cast<uint16_t>(rng());
    s.current_us = static_cast<uint16_t>(rng());
  }
  t.good_frames = rng();
  t.crc_errors = rng();
  t.framing_errors = rng();
  t.overruns = rng();
  t.loop_time_max_us = static_cast<uint16_t>(rng());
  t.uptime_ms = rng();
  t.rx_age_ms = static_cast<uint16_t>(rng());
  const auto out = round_trip(t, 14);
  EXPECT_EQ(out.state, proto::DeviceState::kEstop);
  EXPECT_EQ(out.flags, 0x05);
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(out.servo[i].commanded_us, t.servo[i].commanded_us);
    EXPECT_EQ(out.servo[i].current_us, t.servo[i].current_us);
  }
  EXPECT_EQ(out.good_frames, t.good_frames);
  EXPECT_EQ(out.crc_errors, t.crc_errors);
  EXPECT_EQ(out.framing_errors, t.framing_errors);
  EXPECT_EQ(out.overruns, t.overruns);
  EXPECT_EQ(out.loop_time_max_us, t.loop_time_max_us);
  EXPECT_EQ(out.uptime_ms, t.uptime_ms);
  EXPECT_EQ(out.rx_age_ms, t.rx_age_ms);
  EXPECT_EQ(encode_to_vector(t, 0).size(), proto::kFrameOverhead + proto::kTelemetryWireSize);
}

TEST(Messages, EncodeReturnsZeroWhenCapacityIsShort) {
  for (const auto& s : sample_frames(4)) {
    const proto::Frame f = parse_one(s.bytes);
    // Re-encode the generic frame through the writer at every too-small capacity.
    for (size_t cap = 0; cap <= s.bytes.size(); ++cap) {
      std::vector<uint8_t> out(cap + 1, 0xEE);
      proto::FrameWriter w(out.data(), cap, f.seq, static_cast<proto::MsgType>(f.type));
      for (uint8_t i = 0; i < f.length; ++i) w.u8(f.payload[i]);
      const size_t n = w.finish();
      if (cap < s.bytes.size()) {
        EXPECT_EQ(n, 0u) << s.name << " cap " << cap;
      } else {
        EXPECT_EQ(n, s.bytes.size()) << s.name;
      }
      EXPECT_EQ(out[cap], 0xEE) << s.name << ": wrote past capacity " << cap;
    }
  }
  proto::SetTargets m;
  uint8_t small[19];
  EXPECT_EQ(proto::encode(m, 0, small, sizeof small), 0u);
  EXPECT_EQ(proto::encode(m, 0, nullptr, 100), 0u);
  m.count = 0;
  uint8_t big[64];
  EXPECT_EQ(proto::encode(m, 0, big, sizeof big), 0u);
  m.count = 7;
  EXPECT_EQ(proto::encode(m, 0, big, sizeof big), 0u);
}

TEST(Messages, EncodeFrameReproducesEveryReceivedFrame) {
  for (const auto& s : sample_frames(8)) {
    const proto::Frame f = parse_one(s.bytes);
    std::vector<uint8_t> out(proto::kMaxFrameSize);
    out.resize(proto::encode_frame(f, out.data(), out.size()));
    EXPECT_EQ(out, s.bytes) << s.name;
    std::vector<uint8_t> small(s.bytes.size() - 1);
    EXPECT_EQ(proto::encode_frame(f, small.data(), small.size()), 0u) << s.name;
  }
  proto::Frame bad;
  bad.length = proto::kMaxPayload + 1;
  uint8_t out[proto::kMaxFrameSize + 8];
  EXPECT_EQ(proto::encode_frame(bad, out, sizeof out), 0u);
}

TEST(Messages, WriteFrameCrcRepairsAnEditedFrame) {
  auto bytes = encode_to_vector(proto::Heartbeat{}, 1);
  bytes[2] = 2;  // edit the sequence number in place
  proto::FrameParser p;
  for (uint8_t b : bytes) EXPECT_NE(p.feed(b), proto::ParseStatus::kFrame);
  proto::write_frame_crc(bytes.data());
  EXPECT_EQ(bytes, encode_to_vector(proto::Heartbeat{}, 2));
}

TEST(Messages, WriterRefusesPayloadBeyondMaximum) {
  std::vector<uint8_t> out(200);
  proto::FrameWriter w(out.data(), out.size(), 0, proto::MsgType::kTelemetry);
  for (int i = 0; i <= proto::kMaxPayload; ++i) w.u8(0);
  EXPECT_EQ(w.finish(), 0u);
}

namespace {
proto::Frame raw_frame(uint8_t type, std::vector<uint8_t> payload) {
  proto::Frame f;
  f.type = type;
  f.length = static_cast<uint8_t>(payload.size());
  for (size_t i = 0; i < payload.size(); ++i) f.payload[i] = payload[i];
  return f;
}
}  // namespace

TEST(Messages, DecodeRejectsWrongTypeLengthAndValues) {
  proto::SetTargets st;
  EXPECT_EQ(proto::decode(raw_frame(0x02, {}), st), proto::DecodeStatus::kWrongType);
  EXPECT_EQ(proto::decode(raw_frame(0x03, {}), st), proto::DecodeStatus::kBadLength);  // no servo
  EXPECT_EQ(proto::decode(raw_frame(0x03, {1}), st), proto::DecodeStatus::kBadLength);  // odd
  EXPECT_EQ(proto::decode(raw_frame(0x03, std::vector<uint8_t>(14)), st), proto::DecodeStatus::kBadLength);  // 7
  EXPECT_EQ(proto::decode(raw_frame(0x0A, {1, 2}), st), proto::DecodeStatus::kBadLength);  // half a servo
  EXPECT_EQ(proto::decode(raw_frame(0x0A, std::vector<uint8_t>(28)), st), proto::DecodeStatus::kBadLength);
  EXPECT_EQ(proto::decode(raw_frame(0x03, {0xDC, 0x05, 0x10, 0x00}), st), proto::DecodeStatus::kOk);
  EXPECT_EQ(st.count, 2);
  EXPECT_FALSE(st.has_speed);
  EXPECT_EQ(st.target_us[1], 16);
  EXPECT_EQ(proto::decode(raw_frame(0x0A, {0xDC, 0x05, 0x10, 0x00}), st), proto::DecodeStatus::kOk);
  EXPECT_EQ(st.count, 1);
  EXPECT_TRUE(st.has_speed);
  EXPECT_EQ(st.target_us[0], 1500);
  EXPECT_EQ(st.speed_us_per_s[0], 16);
  proto::Heartbeat hb;
  EXPECT_EQ(proto::decode(raw_frame(0x02, {0}), hb), proto::DecodeStatus::kBadLength);
  proto::Nack nack;
  EXPECT_EQ(proto::decode(raw_frame(0x83, {1, 2, 0, 0}), nack), proto::DecodeStatus::kBadValue);
  EXPECT_EQ(proto::decode(raw_frame(0x83, {1, 2, 8, 0}), nack), proto::DecodeStatus::kBadValue);
  proto::Telemetry t;
  std::vector<uint8_t> payload(proto::kTelemetryWireSize, 0);
  payload[0] = 4;  // no such state
  EXPECT_EQ(proto::decode(raw_frame(0x84, payload), t), proto::DecodeStatus::kBadValue);
  payload.pop_back();
  EXPECT_EQ(proto::decode(raw_frame(0x84, payload), t), proto::DecodeStatus::kBadLength);
  proto::ConfigSet cs;
  EXPECT_EQ(proto::decode(raw_frame(0x09, std::vector<uint8_t>(proto::kDeviceConfigWireSize - 1)), cs),
            proto::DecodeStatus::kBadLength);
}

TEST(Messages, DecodeLeavesOutputUntouchedOnFailure) {
  proto::SetTargets st;
  st.target_us[0] = 1234;
  EXPECT_NE(proto::decode(raw_frame(0x03, {0x02, 1, 2}), st), proto::DecodeStatus::kOk);  // odd
  EXPECT_EQ(st.target_us[0], 1234);
}

TEST(Messages, CheckConfigAcceptsSaneAndRejectsEachViolation) {
  std::mt19937 rng(5);
  const proto::DeviceConfig good = telearm::testing::random_config(rng);
  EXPECT_TRUE(proto::check_config(good).ok);
  auto bad = [&](auto mutate, uint8_t servo) {
    proto::DeviceConfig c = good;
    mutate(c);
    const auto r = proto::check_config(c);
    EXPECT_FALSE(r.ok);
    EXPECT_EQ(r.servo, servo);
  };
  bad([](proto::DeviceConfig& c) { c.servo[2].min_us = proto::kPulseAbsMinUs - 1; }, 2);
  bad([](proto::DeviceConfig& c) { c.servo[3].max_us = proto::kPulseAbsMaxUs + 1; }, 3);
  bad([](proto::DeviceConfig& c) { c.servo[0].min_us = 2000; c.servo[0].max_us = 1000; }, 0);
  bad([](proto::DeviceConfig& c) { c.servo[5].home_us = c.servo[5].max_us + 1; }, 5);
  bad([](proto::DeviceConfig& c) { c.servo[1].max_speed_us_per_s = 0; }, 1);
  bad([](proto::DeviceConfig& c) { c.watchdog_ms = proto::kWatchdogMinMs - 1; }, 0xFF);
  bad([](proto::DeviceConfig& c) { c.telemetry_period_ms = 5; }, 0xFF);
  bad([](proto::DeviceConfig& c) { c.flags = 0x80; }, 0xFF);
  proto::DeviceConfig off = good;
  off.telemetry_period_ms = 0;  // periodic telemetry off is allowed
  EXPECT_TRUE(proto::check_config(off).ok);
}

TEST(Messages, EverySampleDecodesAsItsOwnTypeOnly) {
  // A frame decodes as exactly one message struct: no type confusion between layouts.
  for (const auto& s : sample_frames(6)) {
    const proto::Frame f = parse_one(s.bytes);
    int ok = 0;
    proto::Identify a; proto::Heartbeat b; proto::Disarm c; proto::Estop d; proto::Reset e;
    proto::ConfigGet g; proto::Arm h; proto::SetTargets i; proto::ConfigSet j;
    proto::IdentifyReply k; proto::Ack l; proto::Nack m; proto::Telemetry n; proto::ConfigReply o;
    proto::LeaderSample q;
    ok += proto::decode(f, a) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, b) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, c) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, d) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, e) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, g) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, h) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, i) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, j) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, k) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, l) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, m) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, n) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, o) == proto::DecodeStatus::kOk;
    ok += proto::decode(f, q) == proto::DecodeStatus::kOk;
    EXPECT_EQ(ok, 1) << s.name;
  }
}

TEST(Messages, EveryEnumValueHasAName) {
  for (const auto& s : sample_frames(7)) {
    EXPECT_STRNE(proto::msg_type_name(s.bytes[3]), "unknown") << s.name;
  }
  EXPECT_STREQ(proto::msg_type_name(0x7F), "unknown");
  for (uint8_t r = 1; r <= 7; ++r) EXPECT_STRNE(proto::nack_reason_name(static_cast<proto::NackReason>(r)), "unknown");
  for (uint8_t st = 0; st < proto::kDeviceStateCount; ++st) {
    EXPECT_STRNE(proto::device_state_name(static_cast<proto::DeviceState>(st)), "unknown");
  }
  EXPECT_STREQ(proto::device_state_name(proto::DeviceState::kLinkLost), "LINK_LOST");
  EXPECT_STREQ(proto::parse_status_name(proto::ParseStatus::kCrcError), "crc error");
  EXPECT_STREQ(proto::decode_status_name(proto::DecodeStatus::kBadLength), "bad length");
}
