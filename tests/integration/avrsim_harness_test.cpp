// avrsim_harness_test.cpp — telearm-avrsim checked end to end against a known-answer firmware.
//
// The fixture (fixtures/pulse_fixture.c) puts 1000, 1100, ... 1500 µs pulses at 50 Hz on the six
// servo pins and answers every UART byte with byte + 1. The simulator runs as a real subprocess;
// the tests read its JSON lines and talk through the pty it announces, as a host program would.
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <gtest/gtest.h>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "avrsim_process.hpp"

namespace {

using namespace std::chrono_literals;
using telearm::test::AvrsimProcess;
using telearm::test::PtyClient;
using Clock = std::chrono::steady_clock;

const std::string kExe = TELEARM_AVRSIM_EXE;
const std::string kFixture = PULSE_FIXTURE_ELF;

// What the fixture generates (its kWidthTicks / FRAME_TICKS), channel order = docs/thesis.md §2 pin order.
constexpr double kFixturePulseUs[6] = {1000, 1100, 1200, 1300, 1400, 1500};
constexpr double kFixturePeriodUs = 20000;

std::vector<std::string> fixture_args(std::vector<std::string> extra) {
  std::vector<std::string> args{"--elf", kFixture};
  args.insert(args.end(), extra.begin(), extra.end());
  return args;
}

nlohmann::json expect_ready(AvrsimProcess& sim) {
  auto ready = sim.next_json(5s);
  EXPECT_TRUE(ready.has_value()) << "no first line; stderr: " << sim.stderr_text();
  if (!ready) return {};
  EXPECT_EQ(ready->value("event", ""), "ready");
  EXPECT_EQ(ready->value("mcu", ""), "atmega328p");
  EXPECT_EQ(ready->value("f_cpu", 0u), 16000000u);
  return *ready;
}

std::vector<unsigned char> test_pattern(std::size_t n, unsigned seed) {
  std::vector<unsigned char> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = static_cast<unsigned char>((i * 37u + seed) & 0xffu);
  return v;
}

std::vector<unsigned char> plus_one(const std::vector<unsigned char>& v) {
  std::vector<unsigned char> r(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) r[i] = static_cast<unsigned char>(v[i] + 1u);
  return r;
}

void expect_echo(PtyClient& pty, std::size_t n, unsigned seed) {
  const auto sent = test_pattern(n, seed);
  pty.write_all(sent);
  const auto got = pty.read_exactly(n, 5s);
  ASSERT_EQ(got.size(), n) << "bytes lost or not answered";
  EXPECT_EQ(got, plus_one(sent));
}

TEST(AvrsimHarness, MeasuresFixturePulseWidthsAndPeriods) {
  AvrsimProcess sim(kExe, fixture_args({"--speed", "0", "--duration-s", "1", "--report-hz", "20"}));
  expect_ready(sim);
  int checked = 0;
  double last_t = 0;
  while (auto line = sim.next_json(5s)) {
    if ((*line)["event"] == "stop") {
      EXPECT_EQ((*line)["reason"], "duration");
      EXPECT_DOUBLE_EQ((*line)["t_s"].get<double>(), 1.0);
      break;
    }
    ASSERT_EQ((*line)["event"], "pulses");
    const double t = (*line)["t_s"].get<double>();
    EXPECT_NEAR(t - last_t, 0.05, 1e-6) << "reports must fall every 1/report-hz of simulated time";
    last_t = t;
    ASSERT_EQ((*line)["pulse_us"].size(), 6u);
    ASSERT_EQ((*line)["period_us"].size(), 6u);
    EXPECT_FALSE(line->contains("measured_deg")) << "measured_deg only with --servo-model";
    if (t < 0.05) continue;  // the first frame starts 1 ms in; a period needs two frames
    for (int ch = 0; ch < 6; ++ch) {
      ASSERT_FALSE((*line)["pulse_us"][ch].is_null()) << "channel " << ch << " at t=" << t;
      EXPECT_NEAR((*line)["pulse_us"][ch].get<double>(), kFixturePulseUs[ch], 2.0) << "channel " << ch;
      EXPECT_NEAR((*line)["period_us"][ch].get<double>(), kFixturePeriodUs, 100.0) << "channel " << ch;
    }
    ++checked;
  }
  EXPECT_EQ(checked, 19);
  EXPECT_EQ(sim.wait_exit(5s), 0);
}

TEST(AvrsimHarness, ReportsNullBeforeTheFirstPulse) {
  // 2 kHz reports over 3 ms: the fixture's first pulse starts at 1 ms and ends at 2 ms.
  AvrsimProcess sim(kExe, fixture_args({"--speed", "0", "--duration-s", "0.003", "--report-hz", "2000"}));
  expect_ready(sim);
  auto first = sim.next_event("pulses", 5s);
  ASSERT_TRUE(first);
  EXPECT_NEAR((*first)["t_s"].get<double>(), 0.0005, 1e-9);
  for (int ch = 0; ch < 6; ++ch) {
    EXPECT_TRUE((*first)["pulse_us"][ch].is_null());
    EXPECT_TRUE((*first)["period_us"][ch].is_null());
  }
  std::optional<nlohmann::json> last;
  while (auto line = sim.next_event("pulses", 2s)) last = line;
  ASSERT_TRUE(last);
  // By 2.5 ms channel 0 (base) has completed one pulse but no period yet.
  EXPECT_NEAR((*last)["pulse_us"][0].get<double>(), kFixturePulseUs[0], 2.0);
  EXPECT_TRUE((*last)["period_us"][0].is_null());
  EXPECT_TRUE((*last)["pulse_us"][5].is_null()) << "the gripper's first pulse starts at 7.5 ms";
}

TEST(AvrsimHarness, BytesWrittenToThePtyComeBackTransformed) {
  AvrsimProcess sim(kExe, fixture_args({"--report-hz", "0"}));
  const auto ready = expect_ready(sim);
  PtyClient pty(ready.value("pty", ""));
  // 1000 bytes: far more than simavr's 64-byte RX FIFO, so flow control must hold bytes back.
  expect_echo(pty, 1000, 1);
}

TEST(AvrsimHarness, BytesFlowAtTheFirmwaresBaudRate) {
  // The fixture runs 115200 8N1 with U2X (UBRR 16): 117647 baud, 10 bits per byte = 85.0 µs.
  // The stop line's simulated times of the first byte in and the last byte out bracket the echo
  // of N bytes: N + 1 byte times on the wire, plus the fixture's few cycles per byte between
  // "transmit complete" and its next UDR write. (simavr alone would charge 11 bits per byte.)
  AvrsimProcess sim(kExe, fixture_args({"--report-hz", "0"}));
  const auto ready = expect_ready(sim);
  PtyClient pty(ready.value("pty", ""));
  constexpr std::size_t kBytes = 1500;  // stays inside the fixture's 64-byte ring (TX ~ RX rate)
  constexpr double kByteTime_s = 10.0 / 117647.0;
  const auto sent = test_pattern(kBytes, 11);
  const auto start = Clock::now();
  pty.write_all(sent);
  const auto got = pty.read_exactly(kBytes, 5s);
  const double wall = std::chrono::duration<double>(Clock::now() - start).count();
  EXPECT_EQ(got, plus_one(sent));
  sim.send_signal(SIGTERM);
  const auto stop = sim.next_event("stop", 5s);
  ASSERT_TRUE(stop);
  const double link_s = (*stop)["last_byte_from_mcu_t_s"].get<double>() - (*stop)["first_byte_to_mcu_t_s"].get<double>();
  EXPECT_GE(link_s, (kBytes + 1) * kByteTime_s * 0.999);
  EXPECT_LE(link_s, (kBytes + 1) * kByteTime_s * 1.03);
  // Paced at --speed 1, so the wall clock agrees (loosely: pacing may catch up a short lag).
  EXPECT_GE(wall, 0.8 * kBytes * kByteTime_s);
  std::cout << "echo of " << kBytes << " bytes: " << link_s * 1e3 << " ms simulated, " << wall * 1e3
            << " ms wall; wire time " << (kBytes + 1) * kByteTime_s * 1e3 << " ms\n";
}

TEST(AvrsimHarness, HostCanCloseAndReopenThePty) {
  AvrsimProcess sim(kExe, fixture_args({"--report-hz", "0"}));
  const auto ready = expect_ready(sim);
  const std::string path = ready.value("pty", "");
  for (unsigned round = 0; round < 3; ++round) {
    PtyClient pty(path);
    expect_echo(pty, 100, round);
  }
  // A reply the firmware sends while nobody has the pty open is not delivered to the next opener.
  {
    PtyClient pty(path);
    pty.write_all({0x41});
  }  // closed before the answer (byte time ~93 µs, pty serviced every 0.5 ms) can be read
  std::this_thread::sleep_for(50ms);
  PtyClient pty(path);
  EXPECT_TRUE(pty.read_until_quiet(100ms, 500ms).size() <= 1u);
  expect_echo(pty, 10, 7);
}

TEST(AvrsimHarness, TwoInstancesGetDistinctWorkingPtys) {
  AvrsimProcess a(kExe, fixture_args({"--report-hz", "10"}));
  AvrsimProcess b(kExe, fixture_args({"--report-hz", "10"}));
  const auto ready_a = expect_ready(a);
  const auto ready_b = expect_ready(b);
  ASSERT_NE(ready_a.value("pty", "a"), ready_b.value("pty", "b"));
  PtyClient pty_a(ready_a.value("pty", ""));
  PtyClient pty_b(ready_b.value("pty", ""));
  const auto sent_a = test_pattern(200, 3);
  const auto sent_b = test_pattern(200, 99);
  pty_a.write_all(sent_a);
  pty_b.write_all(sent_b);
  EXPECT_EQ(pty_a.read_exactly(200, 5s), plus_one(sent_a));
  EXPECT_EQ(pty_b.read_exactly(200, 5s), plus_one(sent_b));
  for (auto* sim : {&a, &b}) {
    auto pulses = sim->next_event("pulses", 2s);
    ASSERT_TRUE(pulses);
    EXPECT_NEAR((*pulses)["pulse_us"][3].get<double>(), kFixturePulseUs[3], 2.0);
  }
}

double wall_seconds_for(const std::vector<std::string>& extra) {
  AvrsimProcess sim(kExe, fixture_args(extra));
  const auto start = Clock::now();
  auto stop = sim.next_event("stop", 20s);
  const double wall = std::chrono::duration<double>(Clock::now() - start).count();
  EXPECT_TRUE(stop) << sim.stderr_text();
  if (stop) {
    EXPECT_EQ((*stop)["reason"], "duration");
  }
  EXPECT_EQ(sim.wait_exit(5s), 0);
  return wall;
}

TEST(AvrsimHarness, SpeedOnePacesToTheWallClockAndSpeedZeroDoesNot) {
  const double paced = wall_seconds_for({"--speed", "1", "--duration-s", "1"});
  const double fast = wall_seconds_for({"--speed", "0", "--duration-s", "1"});
  const double quadruple = wall_seconds_for({"--speed", "4", "--duration-s", "2"});
  EXPECT_GE(paced, 0.8);
  EXPECT_LE(paced, 3.0);
  EXPECT_LT(fast, 0.5 * paced);
  EXPECT_GE(quadruple, 0.4);
  EXPECT_LT(quadruple, 0.8 * paced + 0.5);
}

TEST(AvrsimHarness, ServoModelFollowsAtTheRatedSpeed) {
  // Horns start at 0°; targets 45..90° (pulses 1000..1500 µs over 500..2500 µs = 0..180°).
  AvrsimProcess sim(kExe, fixture_args({"--speed", "0", "--duration-s", "0.6", "--report-hz", "100",
                                        "--servo-model", "--servo-initial-deg", "0", "--servo-s-per-60deg",
                                        "0.15"}));
  expect_ready(sim);
  constexpr double kRate = 60.0 / 0.15;  // °/s
  constexpr double kPrint = 1.01e-3;     // angles are printed rounded to 0.001°: two roundings
  std::vector<double> previous(6, 0.0);
  std::optional<nlohmann::json> last;
  bool checked_mid_slew = false;
  while (auto line = sim.next_event("pulses", 5s)) {
    const double t = (*line)["t_s"].get<double>();
    ASSERT_TRUE(line->contains("measured_deg"));
    for (int ch = 0; ch < 6; ++ch) {
      const double deg = (*line)["measured_deg"][ch].get<double>();
      const double target = (kFixturePulseUs[ch] - 500.0) / 2000.0 * 180.0;
      EXPECT_LE(deg, target + kPrint) << "no overshoot";
      EXPECT_GE(deg, previous[ch] - kPrint) << "monotonic approach";
      EXPECT_LE(deg - previous[ch], kRate * 0.01 + kPrint) << "rate limit per 10 ms report";
      previous[ch] = deg;
    }
    // Halfway through the slew of channel 5 (90° at 400°/s = 0.225 s) it is still moving.
    if (std::abs(t - 0.1) < 1e-9) {
      const double deg = (*line)["measured_deg"][5].get<double>();
      EXPECT_GT(deg, 0.5 * kRate * 0.1);
      EXPECT_LT(deg, kRate * 0.1);
      checked_mid_slew = true;
    }
    last = line;
  }
  ASSERT_TRUE(last);
  EXPECT_TRUE(checked_mid_slew);
  for (int ch = 0; ch < 6; ++ch)
    EXPECT_NEAR((*last)["measured_deg"][ch].get<double>(), (kFixturePulseUs[ch] - 500.0) / 2000.0 * 180.0, 0.05);
}

TEST(AvrsimHarness, StopsCleanlyOnSigtermAndOnStdinEof) {
  {
    AvrsimProcess sim(kExe, fixture_args({}));
    expect_ready(sim);
    sim.send_signal(SIGTERM);
    auto stop = sim.next_event("stop", 5s);
    ASSERT_TRUE(stop);
    EXPECT_EQ((*stop)["reason"], "signal");
    EXPECT_EQ(sim.wait_exit(5s), 0);
  }
  {
    AvrsimProcess sim(kExe, fixture_args({"--exit-on-stdin-eof"}));
    expect_ready(sim);
    sim.close_stdin();
    auto stop = sim.next_event("stop", 5s);
    ASSERT_TRUE(stop);
    EXPECT_EQ((*stop)["reason"], "stdin_eof");
    EXPECT_EQ(sim.wait_exit(5s), 0);
  }
}

TEST(AvrsimHarness, RejectsMissingOrForeignElfAndBadArguments) {
  {
    AvrsimProcess sim(kExe, {"--elf", "/nonexistent/telearm_fw.elf"});
    const auto rc = sim.wait_exit(5s);
    ASSERT_TRUE(rc);
    EXPECT_NE(*rc, 0);
    EXPECT_NE(sim.stderr_text().find("/nonexistent/telearm_fw.elf"), std::string::npos) << sim.stderr_text();
    EXPECT_NE(sim.stderr_text().find("--elf"), std::string::npos) << "the message says how to fix it";
    EXPECT_FALSE(sim.next_json(100ms)) << "no ready line for a failed start";
  }
  {
    // A host (x86-64) ELF: right format, wrong machine.
    AvrsimProcess sim(kExe, {"--elf", kExe});
    const auto rc = sim.wait_exit(5s);
    ASSERT_TRUE(rc);
    EXPECT_NE(*rc, 0);
    EXPECT_NE(sim.stderr_text().find("AVR"), std::string::npos) << sim.stderr_text();
  }
  {
    AvrsimProcess sim(kExe, fixture_args({"--speed", "-1"}));
    const auto rc = sim.wait_exit(5s);
    ASSERT_TRUE(rc);
    EXPECT_NE(*rc, 0);
    EXPECT_NE(sim.stderr_text().find("--speed"), std::string::npos) << sim.stderr_text();
  }
  {
    // The ready line names the ELF by absolute path, whatever the caller passed.
    AvrsimProcess sim(kExe, fixture_args({"--speed", "0", "--duration-s", "0.01"}));
    const auto ready = expect_ready(sim);
    EXPECT_EQ(ready.value("elf", "").front(), '/');
    EXPECT_EQ(sim.wait_exit(5s), 0);
  }
}

TEST(AvrsimHarness, PtyLinkPointsAtThePtyWhileRunning) {
  const std::string link = ::testing::TempDir() + "avrsim_pty_link_" + std::to_string(getpid());
  AvrsimProcess sim(kExe, fixture_args({"--report-hz", "0", "--pty-link", link}));
  const auto ready = expect_ready(sim);
  EXPECT_EQ(ready.value("pty_link", ""), link);
  char target[256] = {};
  const ssize_t n = readlink(link.c_str(), target, sizeof target - 1);
  ASSERT_GT(n, 0) << link;
  EXPECT_EQ(std::string(target, static_cast<std::size_t>(n)), ready.value("pty", ""));
  {
    PtyClient pty(link);
    expect_echo(pty, 20, 5);
  }
  sim.send_signal(SIGINT);
  EXPECT_EQ(sim.wait_exit(5s), 0);
  struct stat st {};
  EXPECT_NE(lstat(link.c_str(), &st), 0) << "the link is removed at exit";
}

TEST(AvrsimHarness, EepromImageIsLoadedAndWrittenBackAndCheckedForSize) {
  const std::string path = ::testing::TempDir() + "avrsim_eeprom_image_" + std::to_string(getpid()) + ".bin";
  std::vector<char> image(1024);
  for (std::size_t i = 0; i < image.size(); ++i) image[i] = static_cast<char>((i * 7u + 3u) & 0xffu);
  std::ofstream(path, std::ios::binary).write(image.data(), static_cast<std::streamsize>(image.size()));
  {
    AvrsimProcess sim(kExe, fixture_args({"--speed", "0", "--duration-s", "0.01", "--eeprom", path}));
    const auto ready = expect_ready(sim);
    EXPECT_TRUE(ready["eeprom"]["loaded"].get<bool>());
    EXPECT_EQ(sim.wait_exit(5s), 0) << sim.stderr_text();
  }
  std::ifstream in(path, std::ios::binary);
  const std::vector<char> back((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(back, image) << "the fixture never writes EEPROM, so the image must come back unchanged";

  std::ofstream(path, std::ios::binary | std::ios::trunc).write(image.data(), 100);
  AvrsimProcess bad(kExe, fixture_args({"--speed", "0", "--duration-s", "0.01", "--eeprom", path}));
  const auto rc = bad.wait_exit(5s);
  ASSERT_TRUE(rc);
  EXPECT_NE(*rc, 0);
  EXPECT_NE(bad.stderr_text().find("expected 1024"), std::string::npos) << bad.stderr_text();
  std::remove(path.c_str());
}

TEST(AvrsimHarness, WritesAVcdTraceOfTheServoPins) {
  const std::string path = ::testing::TempDir() + "avrsim_servo_pins_" + std::to_string(getpid()) + ".vcd";
  AvrsimProcess sim(kExe, fixture_args({"--speed", "0", "--duration-s", "0.05", "--vcd", path}));
  ASSERT_TRUE(sim.next_event("stop", 5s));
  ASSERT_EQ(sim.wait_exit(5s), 0);
  std::ifstream in(path);
  ASSERT_TRUE(in) << path;
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string vcd = ss.str();
  for (const char* name : {"base", "shoulder", "elbow", "wrist_pitch", "wrist_roll", "gripper"})
    EXPECT_NE(vcd.find(name), std::string::npos) << name;
  EXPECT_NE(vcd.find("$enddefinitions"), std::string::npos);
  std::remove(path.c_str());
}

}  // namespace
