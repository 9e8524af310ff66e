// corrupted_link_test.cpp — the real firmware in telearm-avrsim behind a corrupting serial line.
//
// A stream of protocol frames goes through a "line" that flips bits, drops, duplicates,
// truncates and splices frames (seeded, so every run is the same), straight into the simulator's
// pty. Every valid SET_TARGETS commands the same fixed pulse per channel, so after the arm has
// settled a pulse that wanders off its target was commanded by a frame that was not valid (the
// thesis's "corrupted serial data caused violent servo jerks"); the slack is the ±2 µs pulse
// accuracy the firmware promises even while its UART receives at the full line rate (measured:
// 0.94 µs worst; before the firmware masked USART interrupts around servo edges it was 4.4 µs).
// The rate limiter keeps one stray frame from moving a pin much, so the exact check is the frame
// count below. The firmware's good-frame
// counter must equal what the shared codec's parser accepts from the very same bytes: exactly
// the valid frames got through, and the pty bridge lost or invented no byte. After the storm,
// clean frames must still move the arm (the link is not wedged).
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <gtest/gtest.h>
#include <iostream>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "avrsim_process.hpp"
#include "telearm/link/protocol/protocol.hpp"

namespace {

using namespace std::chrono_literals;
namespace proto = telearm::protocol;
using telearm::test::AvrsimProcess;
using telearm::test::PtyClient;
using Bytes = std::vector<unsigned char>;

const std::string kExe = TELEARM_AVRSIM_EXE;
const std::string kFirmware = TELEARM_FIRMWARE_ELF_PATH;
// Per-channel targets of every valid command: distinct, near home (1500) so settling is quick.
constexpr std::uint16_t kTargetUs[6] = {1470, 1480, 1490, 1510, 1520, 1530};
constexpr double kJitterUs = 2.0;

template <typename Msg>
Bytes frame_of(const Msg& m, std::uint8_t seq) {
  std::uint8_t buf[proto::kMaxFrameSize];
  const std::size_t n = proto::encode(m, seq, buf, sizeof buf);
  return Bytes(buf, buf + n);
}

struct Stream {
  Bytes bytes;
  std::size_t frames = 0, corrupted = 0;
};

// The corrupting line. 30 % of frames are damaged, one way each; an ARM every 50 frames brings
// the device back if damage ever starves its watchdog (LINK_LOST holds, ARM resumes).
Stream corrupted_stream(std::size_t n_frames, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  proto::SetTargets command;
  for (int i = 0; i < 6; ++i) command.target_us[i] = kTargetUs[i];
  Stream s;
  std::uint8_t seq = 0;
  Bytes pending_splice;
  for (std::size_t i = 0; i < n_frames; ++i) {
    Bytes f;
    if (i % 50 == 0) {
      f = frame_of(proto::Arm{}, ++seq);
    } else {
      f = frame_of(command, ++seq);
    }
    ++s.frames;
    if (i % 50 == 0 || u(rng) >= 0.3) {
      s.bytes.insert(s.bytes.end(), f.begin(), f.end());
      continue;
    }
    ++s.corrupted;
    switch (rng() % 5) {
      case 0: {  // 1..3 bit flips anywhere, start byte and CRC included
        const int flips = 1 + static_cast<int>(rng() % 3);
        for (int k = 0; k < flips; ++k) f[rng() % f.size()] ^= static_cast<unsigned char>(1u << (rng() % 8));
        s.bytes.insert(s.bytes.end(), f.begin(), f.end());
        break;
      }
      case 1:  // dropped
        break;
      case 2:  // duplicated (same SEQ twice: a valid frame, commanded twice)
        s.bytes.insert(s.bytes.end(), f.begin(), f.end());
        s.bytes.insert(s.bytes.end(), f.begin(), f.end());
        break;
      case 3:  // truncated
        s.bytes.insert(s.bytes.end(), f.begin(), f.begin() + static_cast<long>(1 + rng() % (f.size() - 1)));
        break;
      default: {  // spliced: head of this frame, tail of the next one (different SEQ and CRC)
        const Bytes g = frame_of(command, static_cast<std::uint8_t>(seq + 1));
        const std::size_t cut = 1 + rng() % (f.size() - 1);
        s.bytes.insert(s.bytes.end(), f.begin(), f.begin() + static_cast<long>(cut));
        s.bytes.insert(s.bytes.end(), g.begin() + static_cast<long>(cut), g.end());
        break;
      }
    }
  }
  return s;
}

// What a receiver following the protocol accepts from the damaged stream (the firmware feeds
// the same parser; no inter-byte timeout fires because the stream never pauses). `foreign`
// counts accepted SET_TARGETS asking for anything but the fixed targets: non-zero would mean
// this seed lets a damaged frame pass the CRC, which the test reports instead of blaming the
// firmware.
struct Acceptance {
  std::uint32_t frames = 0;
  std::size_t foreign = 0;
};

Acceptance reference_acceptance(const Bytes& bytes) {
  proto::FrameParser parser;
  Acceptance a;
  auto check = [&](const proto::Frame& f) {
    proto::SetTargets m;
    if (f.type != static_cast<uint8_t>(proto::MsgType::kSetTargets) || proto::decode(f, m) != proto::DecodeStatus::kOk)
      return;
    for (std::uint8_t i = 0; i < m.count; ++i)
      if (m.target_us[i] != kTargetUs[i]) ++a.foreign;
  };
  for (const unsigned char b : bytes) {
    if (parser.feed(b) == proto::ParseStatus::kFrame) check(parser.frame());
    while (parser.pending())
      if (parser.poll() == proto::ParseStatus::kFrame) check(parser.frame());
  }
  a.frames = parser.stats().frames;
  return a;
}

std::optional<proto::Telemetry> last_telemetry(const Bytes& bytes) {
  proto::FrameParser parser;
  std::optional<proto::Telemetry> last;
  auto take = [&](const proto::Frame& f) {
    proto::Telemetry t;
    if (f.type == static_cast<uint8_t>(proto::MsgType::kTelemetry) && proto::decode(f, t) == proto::DecodeStatus::kOk)
      last = t;
  };
  for (const unsigned char b : bytes) {
    if (parser.feed(b) == proto::ParseStatus::kFrame) take(parser.frame());
    while (parser.pending())
      if (parser.poll() == proto::ParseStatus::kFrame) take(parser.frame());
  }
  return last;
}

TEST(CorruptedLinkInAvrsim, DamagedFramesNeverMoveTheServosAndAreAllRejected) {
  // 4000 frames = ~6.5 s at 115200 baud, paced in real time so the line never pauses (a pause
  // would let the firmware's 10 ms inter-byte timeout act, which the reference parser lacks).
  // TELEARM_CORRUPT_FRAMES=100000 for the long run (~3 min).
  std::size_t n_frames = 4000;
  if (const char* env = std::getenv("TELEARM_CORRUPT_FRAMES")) n_frames = std::strtoul(env, nullptr, 10);
  const Stream stream = corrupted_stream(n_frames, 20141031);
  const Acceptance expected = reference_acceptance(stream.bytes);
  ASSERT_EQ(expected.foreign, 0u) << "this seed lets a damaged frame pass the CRC";

  AvrsimProcess sim(kExe, {"--elf", kFirmware, "--report-hz", "100"});
  auto ready = sim.next_json(5s);
  ASSERT_TRUE(ready) << sim.stderr_text();
  PtyClient pty((*ready)["pty"].get<std::string>());

  std::atomic<bool> storm_done{false};
  std::thread writer([&] {
    // Writes block on the pty's back-pressure, so this runs at the simulated line rate.
    pty.write_all(stream.bytes);
    storm_done = true;
  });

  std::size_t reports = 0, settled_reports = 0, deviations = 0;
  double worst_us = 0;
  std::optional<double> first_pulse_t;
  // Checks every "pulses" line that has arrived (waiting up to `wait` for the first one).
  const auto scan_reports = [&](std::chrono::milliseconds wait) {
    for (auto line = sim.next_json(wait); line; line = sim.next_json(0ms)) {
      if ((*line)["event"] != "pulses") continue;
      ++reports;
      const double t = (*line)["t_s"].get<double>();
      const auto& p = (*line)["pulse_us"];
      if (!p[0].is_null() && !first_pulse_t) first_pulse_t = t;
      // 30 µs from home at the default 1000 µs/s takes 30 ms; allow 0.2 s to settle.
      if (!first_pulse_t || t < *first_pulse_t + 0.2) continue;
      ++settled_reports;
      for (int ch = 0; ch < 6; ++ch) {
        const double dev = p[ch].is_null() ? 1e9 : std::abs(p[ch].get<double>() - kTargetUs[ch]);
        worst_us = std::max(worst_us, dev);
        if (dev > kJitterUs) ++deviations;
      }
    }
  };
  while (!storm_done) scan_reports(100ms);
  writer.join();

  // The firmware's own count of valid frames, from its telemetry once the storm has drained:
  // the kernel's pty buffers still hold seconds of line time when the writer returns, so keep
  // checking pulses and wait until the count stops growing.
  std::optional<proto::Telemetry> telemetry;
  for (int i = 0; i < 100; ++i) {
    scan_reports(0ms);
    const auto now = last_telemetry(pty.read_until_quiet(300ms, 300ms));
    if (now && telemetry && now->good_frames == telemetry->good_frames) break;
    if (now) telemetry = now;
  }
  scan_reports(0ms);
  std::cout << stream.frames << " frames, " << stream.corrupted << " damaged, " << expected.frames
            << " valid on the wire; " << reports << " reports, " << settled_reports
            << " settled, worst deviation " << worst_us << " us\n";
  EXPECT_EQ(deviations, 0u) << "a pulse moved that no valid frame commanded (worst " << worst_us << " us)";
  EXPECT_GT(settled_reports, reports / 2) << "the arm must be armed and pulsing for most of the storm";
  ASSERT_TRUE(telemetry);
  std::cout << "firmware: good " << telemetry->good_frames << ", crc errors " << telemetry->crc_errors
            << ", framing errors " << telemetry->framing_errors << ", overruns " << telemetry->overruns
            << ", wire bytes " << stream.bytes.size() << '\n';
  EXPECT_EQ(telemetry->good_frames, expected.frames) << "frames accepted by the firmware vs by the codec";
  EXPECT_GT(telemetry->crc_errors + telemetry->framing_errors, 0u) << "the damage must have been seen";

  // After the storm: clean ARM + SET_TARGETS still work.
  proto::SetTargets m;
  for (auto& t : m.target_us) t = 1600;
  Bytes clean = frame_of(proto::Arm{}, 1);
  for (int i = 0; i < 40; ++i) {
    const Bytes f = frame_of(m, static_cast<std::uint8_t>(2 + i));
    clean.insert(clean.end(), f.begin(), f.end());
  }
  pty.write_all(clean);
  bool reached = false;
  while (auto line = sim.next_event("pulses", 2s)) {
    const auto& p = (*line)["pulse_us"];
    reached = std::all_of(p.begin(), p.end(), [](const auto& v) { return !v.is_null() && std::abs(v.template get<double>() - 1600.0) <= 2.0; });
    if (reached) break;
  }
  EXPECT_TRUE(reached) << "clean frames after the storm did not move the arm to 1600 us";
  sim.send_signal(SIGTERM);
  if (auto stop = sim.next_event("stop", 5s)) std::cout << stop->dump() << '\n';
  EXPECT_EQ(sim.wait_exit(5s), 0);
}

}  // namespace
