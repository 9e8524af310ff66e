// real_firmware_smoke_test.cpp — the real telearm firmware ELF boots inside telearm-avrsim.
//
// Checks what must hold before any host talks to the arm: after boot no servo pin pulses (no
// sweep: the thesis controller drove every servo to 0° here), the device streams well-formed
// protocol v1 frames over the pty, and a lone 0xFE (the thesis's "say who you are") is answered
// with an IDENTIFY_REPLY. Frames are decoded with the shared protocol codec, not by hand.
#include <chrono>
#include <cstring>
#include <gtest/gtest.h>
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

}  // namespace
