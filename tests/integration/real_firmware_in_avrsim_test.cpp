// real_firmware_in_avrsim_test.cpp — the real telearm firmware ELF running inside telearm-avrsim.
//
// Checks what must hold before any host talks to the arm: after boot no servo pin pulses (no
// sweep: the thesis controller drove every servo to 0° here), the device streams well-formed
// protocol v1 frames over the pty, and a lone 0xFE (the thesis's "say who you are") is answered
// with an IDENTIFY_REPLY. Then, driven by raw protocol frames (no session library), commanded
// targets must appear as measured pulse widths on the pins, and be held when the host goes
// silent, and a stored CONFIG must survive a simulator restart through --eeprom. Frames are
// built and decoded with the shared protocol codec, not by hand.
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cmath>
#include <thread>
#include <cstring>
#include <optional>
#include <gtest/gtest.h>
#include <iostream>
#include <string>
#include <vector>

#include "avrsim_process.hpp"
#include "telearm/link/protocol/protocol.hpp"

namespace {

using namespace std::chrono_literals;
namespace proto = telearm::protocol;
using telearm::test::AvrsimProcess;
using telearm::test::PtyClient;

const std::string kExe = TELEARM_AVRSIM_EXE;
const std::string kFirmware = TELEARM_FIRMWARE_ELF_PATH;

struct Decoded {
  std::vector<proto::Frame> frames;
  proto::ParserStats stats;
};

Decoded decode_stream(const std::vector<unsigned char>& bytes) {
  proto::FrameParser parser;
  Decoded out;
  for (const unsigned char b : bytes) {
    if (parser.feed(b) == proto::ParseStatus::kFrame) out.frames.push_back(parser.frame());
    while (parser.pending())
      if (parser.poll() == proto::ParseStatus::kFrame) out.frames.push_back(parser.frame());
  }
  out.stats = parser.stats();
  return out;
}

TEST(RealFirmwareInAvrsim, BootsWithoutPulsesAndAnswersSayWhoYouAre) {
  AvrsimProcess sim(kExe, {"--elf", kFirmware, "--report-hz", "20"});
  auto ready = sim.next_json(5s);
  ASSERT_TRUE(ready) << sim.stderr_text();
  ASSERT_EQ((*ready)["event"], "ready");
  PtyClient pty((*ready)["pty"].get<std::string>());

  // 0.5 s of boot (paced, real time): every report shows no pulse on any of the six pins.
  int reports = 0;
  while (auto line = sim.next_event("pulses", 2s)) {
    for (int ch = 0; ch < 6; ++ch) EXPECT_TRUE((*line)["pulse_us"][ch].is_null()) << "channel " << ch << " pulses at boot";
    if (++reports == 10) break;
  }
  EXPECT_EQ(reports, 10);

  // Unprompted traffic is telemetry only; nothing identifies itself before being asked.
  const Decoded before = decode_stream(pty.read_until_quiet(300ms, 300ms));
  for (const auto& f : before.frames) {
    EXPECT_NE(f.type, static_cast<uint8_t>(proto::MsgType::kIdentifyReply));
    if (f.type == static_cast<uint8_t>(proto::MsgType::kTelemetry)) {
      proto::Telemetry t;
      ASSERT_EQ(proto::decode(f, t), proto::DecodeStatus::kOk);
      EXPECT_EQ(t.state, proto::DeviceState::kDisarmed) << "the device boots disarmed";
    }
  }

  pty.write_all({0xFE});
  const auto reply_bytes = pty.read_until_quiet(200ms, 1s);
  ASSERT_FALSE(reply_bytes.empty()) << "no bytes after 0xFE";
  const Decoded after = decode_stream(reply_bytes);
  EXPECT_EQ(after.stats.crc_errors, 0u) << "the pty bridge corrupted or lost bytes";
  bool identified = false;
  for (const auto& f : after.frames) {
    if (f.type != static_cast<uint8_t>(proto::MsgType::kIdentifyReply)) continue;
    proto::IdentifyReply id;
    ASSERT_EQ(proto::decode(f, id), proto::DecodeStatus::kOk);
    EXPECT_EQ(id.req_seq, 0) << "a legacy 0xFE is answered with req_seq 0";
    EXPECT_EQ(id.protocol_version, proto::kProtocolVersion);
    EXPECT_EQ(id.servo_count, 6);
    EXPECT_EQ(std::string(id.name, strnlen(id.name, proto::kDeviceNameSize)).rfind("telearm", 0), 0u);
    identified = true;
  }
  EXPECT_TRUE(identified) << "no IDENTIFY_REPLY among " << after.frames.size() << " frames";

  // Still no pulses after the exchange: identifying must not move anything.
  auto line = sim.next_event("pulses", 2s);
  ASSERT_TRUE(line);
  for (int ch = 0; ch < 6; ++ch) EXPECT_TRUE((*line)["pulse_us"][ch].is_null());
}

// Sends protocol frames on the pty and collects the device's frames from it.
class Link {
 public:
  explicit Link(PtyClient& pty) : pty_(pty) {}

  template <typename Msg>
  std::uint8_t send(const Msg& m) {
    std::uint8_t buf[proto::kMaxFrameSize];
    const std::size_t n = proto::encode(m, ++seq_, buf, sizeof buf);
    EXPECT_GT(n, 0u);
    pty_.write_all(std::vector<unsigned char>(buf, buf + n));
    return seq_;
  }

  // Frames that arrived within `for_how_long`.
  std::vector<proto::Frame> collect(std::chrono::milliseconds for_how_long) {
    const auto bytes = pty_.read_until_quiet(for_how_long, for_how_long);
    std::vector<proto::Frame> out;
    for (const unsigned char b : bytes) {
      if (parser_.feed(b) == proto::ParseStatus::kFrame) out.push_back(parser_.frame());
      while (parser_.pending())
        if (parser_.poll() == proto::ParseStatus::kFrame) out.push_back(parser_.frame());
    }
    return out;
  }
  // Collects frames until `done(all frames so far)` holds or `timeout` passes. Conditions, not
  // fixed windows: on a loaded host the paced simulator may run behind the wall clock.
  template <typename Pred>
  std::vector<proto::Frame> collect_until(Pred done, std::chrono::milliseconds timeout) {
    std::vector<proto::Frame> all;
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      const auto more = collect(50ms);
      all.insert(all.end(), more.begin(), more.end());
      if (done(all)) break;
    }
    return all;
  }
  [[nodiscard]] const proto::ParserStats& stats() const { return parser_.stats(); }

 private:
  PtyClient& pty_;
  proto::FrameParser parser_;
  std::uint8_t seq_ = 0;
};

std::optional<proto::Telemetry> last_telemetry(const std::vector<proto::Frame>& frames) {
  std::optional<proto::Telemetry> last;
  for (const auto& f : frames) {
    proto::Telemetry t;
    if (f.type == static_cast<uint8_t>(proto::MsgType::kTelemetry) && proto::decode(f, t) == proto::DecodeStatus::kOk)
      last = t;
  }
  return last;
}

TEST(RealFirmwareInAvrsim, CommandedTargetsAppearAsMeasuredPulsesAndAreHeldOnLinkLoss) {
  AvrsimProcess sim(kExe, {"--elf", kFirmware, "--report-hz", "50"});
  auto ready = sim.next_json(5s);
  ASSERT_TRUE(ready) << sim.stderr_text();
  PtyClient pty((*ready)["pty"].get<std::string>());
  Link link(pty);

  const std::uint8_t arm_seq = link.send(proto::Arm{});
  const auto is_arm_ack = [&](const proto::Frame& f) {
    proto::Ack ack;
    return f.type == static_cast<uint8_t>(proto::MsgType::kAck) && proto::decode(f, ack) == proto::DecodeStatus::kOk &&
           ack.acked_seq == arm_seq && ack.acked_type == static_cast<uint8_t>(proto::MsgType::kArm);
  };
  const auto after_arm = link.collect_until(
      [&](const std::vector<proto::Frame>& fs) { return std::any_of(fs.begin(), fs.end(), is_arm_ack); }, 3s);
  ASSERT_TRUE(std::any_of(after_arm.begin(), after_arm.end(), is_arm_ack)) << "no ACK for ARM";

  // Targets inside the default limits (544..2400 µs); the firmware slews at most 1000 µs/s from
  // home (1500), so 1000 and 2000 µs are reached after 0.5 s. Re-sent every 50 ms (5x inside the
  // 250 ms watchdog), as a host streaming commands would.
  proto::SetTargets cmd;
  const std::uint16_t targets[6] = {1000, 1200, 1400, 1600, 1800, 2000};
  for (int i = 0; i < 6; ++i) cmd.target_us[i] = targets[i];
  // Command for 0.8 s of *simulated* time (slew 0.5 s + margin), judged from the reports' t_s.
  std::optional<nlohmann::json> latest;
  std::optional<double> t_first_command;
  const auto give_up = std::chrono::steady_clock::now() + 10s;
  while (std::chrono::steady_clock::now() < give_up) {
    link.send(cmd);
    link.collect(50ms);
    while (auto line = sim.next_json(1ms))
      if ((*line)["event"] == "pulses") latest = line;
    if (!latest) continue;
    const double t = (*latest)["t_s"].get<double>();
    if (!t_first_command) t_first_command = t;
    if (t >= *t_first_command + 0.8) break;
  }
  ASSERT_TRUE(latest && t_first_command);
  ASSERT_GE((*latest)["t_s"].get<double>(), *t_first_command + 0.8) << "simulator too slow";
  const auto& settled = *latest;
  std::cout << "commanded 1000..2000 us, measured " << settled["pulse_us"].dump() << '\n';
  for (int ch = 0; ch < 6; ++ch) {
    ASSERT_FALSE(settled["pulse_us"][ch].is_null()) << "channel " << ch;
    EXPECT_NEAR(settled["pulse_us"][ch].get<double>(), targets[ch], 2.0) << "channel " << ch;
    EXPECT_NEAR(settled["period_us"][ch].get<double>(), 20000.0, 100.0) << "channel " << ch;
  }

  // The host goes silent: after the 250 ms watchdog the device reports LINK_LOST and keeps
  // emitting the same pulses (hold, not limp, not a jump).
  const auto frames = link.collect_until(
      [](const std::vector<proto::Frame>& fs) {
        const auto t = last_telemetry(fs);
        return t && t->state == proto::DeviceState::kLinkLost;
      },
      5s);
  const auto telemetry = last_telemetry(frames);
  ASSERT_TRUE(telemetry);
  EXPECT_EQ(telemetry->state, proto::DeviceState::kLinkLost);
  auto held = sim.next_event("pulses", 2s);
  ASSERT_TRUE(held);
  for (int ch = 0; ch < 6; ++ch) {
    ASSERT_FALSE((*held)["pulse_us"][ch].is_null()) << "channel " << ch << " stopped pulsing on link loss";
    EXPECT_NEAR((*held)["pulse_us"][ch].get<double>(), targets[ch], 2.0) << "channel " << ch;
  }
  EXPECT_EQ(link.stats().crc_errors, 0u);
}

// One simulator run with --eeprom: CONFIG_GET, optionally CONFIG_SET, then a clean stop.
struct ConfigRun {
  proto::DeviceConfig read;
  bool defaults_flag = false;  // TELEMETRY said the EEPROM failed its CRC (safe defaults)
  bool set_acked = false;
};

ConfigRun run_with_eeprom(const std::string& eeprom, const proto::DeviceConfig* to_store) {
  ConfigRun out;
  AvrsimProcess sim(kExe, {"--elf", kFirmware, "--report-hz", "0", "--eeprom", eeprom});
  auto ready = sim.next_json(5s);
  EXPECT_TRUE(ready) << sim.stderr_text();
  if (!ready) return out;
  PtyClient pty((*ready)["pty"].get<std::string>());
  Link link(pty);
  const std::uint8_t get_seq = link.send(proto::ConfigGet{});
  std::uint8_t set_seq = 0;
  bool got_reply = false;
  const auto has = [](const std::vector<proto::Frame>& fs, proto::MsgType type) {
    return std::any_of(fs.begin(), fs.end(), [&](const proto::Frame& f) { return f.type == static_cast<uint8_t>(type); });
  };
  const auto first_frames = link.collect_until(
      [&](const std::vector<proto::Frame>& fs) {
        return has(fs, proto::MsgType::kConfigReply) && has(fs, proto::MsgType::kTelemetry);
      },
      3s);
  for (const auto& f : first_frames) {
    proto::ConfigReply r;
    if (f.type == static_cast<uint8_t>(proto::MsgType::kConfigReply) && proto::decode(f, r) == proto::DecodeStatus::kOk &&
        r.req_seq == get_seq) {
      out.read = r.config;
      got_reply = true;
    }
    proto::Telemetry t;
    if (f.type == static_cast<uint8_t>(proto::MsgType::kTelemetry) && proto::decode(f, t) == proto::DecodeStatus::kOk)
      out.defaults_flag = (t.flags & proto::kTelemetryFlagConfigDefaults) != 0;
  }
  EXPECT_TRUE(got_reply) << "no CONFIG_REPLY";
  if (to_store) {
    proto::ConfigSet set;
    set.config = *to_store;
    set_seq = link.send(set);
    const auto set_frames = link.collect_until(
        [&](const std::vector<proto::Frame>& fs) { return has(fs, proto::MsgType::kAck) || has(fs, proto::MsgType::kNack); },
        3s);
    for (const auto& f : set_frames) {
      proto::Ack ack;
      if (f.type == static_cast<uint8_t>(proto::MsgType::kAck) && proto::decode(f, ack) == proto::DecodeStatus::kOk &&
          ack.acked_seq == set_seq)
        out.set_acked = true;
    }
  }
  sim.send_signal(SIGTERM);
  EXPECT_EQ(sim.wait_exit(5s), 0) << sim.stderr_text();
  return out;
}

bool same_config(const proto::DeviceConfig& a, const proto::DeviceConfig& b) {
  std::uint8_t wa[proto::kMaxFrameSize], wb[proto::kMaxFrameSize];
  proto::ConfigSet ma, mb;
  ma.config = a;
  mb.config = b;
  const std::size_t na = proto::encode(ma, 0, wa, sizeof wa);
  const std::size_t nb = proto::encode(mb, 0, wb, sizeof wb);
  return na == nb && na > 0 && std::memcmp(wa, wb, na) == 0;  // compare the wire images
}

TEST(RealFirmwareInAvrsim, StoredConfigSurvivesASimulatorRestartWithEeprom) {
  const std::string eeprom = ::testing::TempDir() + "avrsim_eeprom_" + std::to_string(getpid()) + ".bin";
  std::remove(eeprom.c_str());

  // Fresh board: erased EEPROM fails its CRC, so the firmware runs on its safe defaults.
  const ConfigRun first = run_with_eeprom(eeprom, nullptr);
  EXPECT_TRUE(first.defaults_flag);
  proto::DeviceConfig changed = first.read;
  changed.telemetry_period_ms = 100;
  changed.servo[0].home_us = 1400;
  changed.servo[5].max_us = 2300;
  ASSERT_TRUE(proto::check_config(changed).ok);
  ASSERT_FALSE(same_config(changed, first.read));

  const ConfigRun store = run_with_eeprom(eeprom, &changed);
  EXPECT_TRUE(store.set_acked) << "CONFIG_SET not acknowledged";

  // Restarted simulator, same EEPROM image: the stored config is back, with a valid CRC.
  const ConfigRun after = run_with_eeprom(eeprom, nullptr);
  EXPECT_TRUE(same_config(after.read, changed));
  EXPECT_FALSE(after.defaults_flag);
  std::remove(eeprom.c_str());
}

}  // namespace
