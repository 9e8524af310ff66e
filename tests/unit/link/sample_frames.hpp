// One valid, fully populated frame of every protocol v1 message type, with field values drawn
// from a seeded generator: the shared input of the codec tests, the fuzz seed corpus and the
// benchmarks' sanity checks.
#ifndef TELEARM_TESTS_UNIT_LINK_SAMPLE_FRAMES_HPP
#define TELEARM_TESTS_UNIT_LINK_SAMPLE_FRAMES_HPP

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "telearm/link/protocol/protocol.hpp"

namespace telearm::testing {

namespace proto = telearm::protocol;

struct SampleFrame {
  std::string name;
  std::vector<uint8_t> bytes;
};

template <class Msg>
std::vector<uint8_t> encode_to_vector(const Msg& m, uint8_t seq) {
  std::vector<uint8_t> out(proto::kMaxFrameSize);
  const size_t n = proto::encode(m, seq, out.data(), out.size());
  out.resize(n);
  return out;
}

inline proto::DeviceConfig random_config(std::mt19937& rng) {
  proto::DeviceConfig c;
  std::uniform_int_distribution<int> lo(500, 1400), hi(1600, 2500), speed(1, 65535);
  for (auto& s : c.servo) {
    s.min_us = static_cast<uint16_t>(lo(rng));
    s.max_us = static_cast<uint16_t>(hi(rng));
    s.max_speed_us_per_s = static_cast<uint16_t>(speed(rng));
    s.home_us = static_cast<uint16_t>((s.min_us + s.max_us) / 2);
  }
  c.watchdog_ms = static_cast<uint16_t>(std::uniform_int_distribution<int>(20, 10000)(rng));
  c.telemetry_period_ms = static_cast<uint16_t>(std::uniform_int_distribution<int>(10, 1000)(rng));
  c.flags = proto::kConfigFlagHoldHomeAtBoot;
  return c;
}

// Every message type once; `seed` makes the payloads differ between calls.
inline std::vector<SampleFrame> sample_frames(uint32_t seed) {
  std::mt19937 rng(seed);
  auto u8 = [&] { return static_cast<uint8_t>(std::uniform_int_distribution<int>(0, 255)(rng)); };
  auto u16 = [&] { return static_cast<uint16_t>(std::uniform_int_distribution<int>(0, 65535)(rng)); };
  auto u32 = [&] { return static_cast<uint32_t>(rng()); };
  std::vector<SampleFrame> v;
  v.push_back({"identify", encode_to_vector(proto::Identify{}, u8())});
  v.push_back({"heartbeat", encode_to_vector(proto::Heartbeat{}, u8())});
  v.push_back({"disarm", encode_to_vector(proto::Disarm{}, u8())});
  v.push_back({"estop", encode_to_vector(proto::Estop{}, u8())});
  v.push_back({"reset", encode_to_vector(proto::Reset{}, u8())});
  v.push_back({"config_get", encode_to_vector(proto::ConfigGet{}, u8())});
  v.push_back({"arm", encode_to_vector(proto::Arm{}, u8())});
  proto::SetTargets st;
  for (auto& t : st.target_us) t = static_cast<uint16_t>(std::uniform_int_distribution<int>(500, 2500)(rng));
  v.push_back({"set_targets", encode_to_vector(st, u8())});
  st.has_speed = true;
  st.count = 4;
  for (auto& s : st.speed_us_per_s) s = u16();
  v.push_back({"set_targets_speed", encode_to_vector(st, u8())});
  proto::ConfigSet cs;
  cs.config = random_config(rng);
  v.push_back({"config_set", encode_to_vector(cs, u8())});
  proto::IdentifyReply id;
  id.req_seq = u8();
  id.fw_major = u8();
  id.fw_minor = u8();
  id.fw_patch = u8();
  const char name[] = "telearm-fw";
  for (size_t i = 0; i < sizeof name - 1; ++i) id.name[i] = name[i];
  for (auto& l : id.limits) {
    l.min_us = u16();
    l.max_us = u16();
  }
  v.push_back({"identify_reply", encode_to_vector(id, u8())});
  v.push_back({"ack", encode_to_vector(proto::Ack{u8(), u8(), u8()}, u8())});
  v.push_back({"nack", encode_to_vector(proto::Nack{u8(), u8(), proto::NackReason::kState, u8()}, u8())});
  proto::Telemetry t;
  t.state = proto::DeviceState::kLinkLost;
  t.flags = u8();
  for (auto& s : t.servo) {
    s.commanded_us = u16();
    s.current_us = u16();
  }
  t.good_frames = u32();
  t.crc_errors = u32();
  t.framing_errors = u32();
  t.overruns = u32();
  t.loop_time_max_us = u16();
  t.uptime_ms = u32();
  t.rx_age_ms = u16();
  v.push_back({"telemetry", encode_to_vector(t, u8())});
  proto::ConfigReply cr;
  cr.req_seq = u8();
  cr.config = random_config(rng);
  v.push_back({"config_reply", encode_to_vector(cr, u8())});
  proto::LeaderSample ls;
  ls.sample_seq = u16();
  for (auto& c : ls.counts) c = static_cast<uint16_t>(u16() & proto::kLeaderAdcMaxCounts);
  ls.uptime_ms = u32();
  v.push_back({"leader_sample", encode_to_vector(ls, u8())});
  return v;
}

}  // namespace telearm::testing

#endif
