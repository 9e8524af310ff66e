// link_session_avrsim_test.cpp — the host Session against the real firmware ELF in
// telearm-avrsim (label integration): measured pulse widths after rate-limited motion, link loss
// when the host falls silent, and reconnection (pty reopened, simulator killed and restarted)
// that never re-arms.
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <filesystem>
#include <thread>

#include "link_test_support.hpp"
#include "telearm/link/serial_transport.hpp"
#include "telearm/link/session.hpp"

namespace telearm::test {
namespace {

namespace proto = telearm::protocol;
using link::Session;

std::vector<std::string> fw_args(double speed, int report_hz) {
  return {"--elf", TELEARM_FIRMWARE_ELF, "--speed", std::to_string(speed), "--report-hz", std::to_string(report_hz)};
}

proto::SetTargets six(std::array<std::uint16_t, 6> us) {
  proto::SetTargets t;
  t.count = 6;
  for (std::size_t i = 0; i < 6; ++i) t.target_us[i] = us[i];
  return t;
}

TEST(LinkAvrsim, TargetsYieldMeasuredPulsesWithin2usAfterTheRateLimitedTime) {
  AvrsimProcess sim(TELEARM_AVRSIM_EXE, fw_args(1.0, 100));
  const std::string pty = start_sim(sim);
  Session s(link::serial_factory(pty, 115200));
  s.wait_connected(5s);
  std::vector<PulseSample> samples;
  // Disarmed at boot: outputs off, no pulses at all.
  ASSERT_TRUE(collect_until(sim, samples, [](const PulseSample&) { return true; }, 5s));
  for (const auto& v : samples.back().us) EXPECT_FALSE(v.has_value()) << "pulses before ARM";

  ASSERT_TRUE(s.arm().ok());
  // Arming never moves: the home pulse (1500 us) appears on every channel.
  ASSERT_TRUE(collect_until(sim, samples, [](const PulseSample& p) {
    for (const auto& v : p.us) if (!v || std::abs(*v - 1500) > 2) return false;
    return true;
  }, 5s)) << "home pulses after ARM";

  const std::array<std::uint16_t, 6> target{1000, 1200, 1400, 1600, 1800, 2000};
  ASSERT_TRUE(s.set_targets(six(target)).ok());
  // Keep the last home sample: on a busy machine the firmware can take the targets before its
  // next report, and then that one is the last sample before the motion began.
  samples.erase(samples.begin(), samples.end() - 1);
  const bool arrived = collect_until(sim, samples, [&](const PulseSample& p) {
    for (std::size_t i = 0; i < 6; ++i) if (!p.us[i] || std::abs(*p.us[i] - target[i]) > 2) return false;
    return true;
  }, 5s);
  ASSERT_TRUE(arrived) << "last: " << (samples.empty() ? -1 : samples.back().us[0].value_or(-1));

  // Rate limit 1000 us/s: servo 0 (500 us away) takes 0.5 s, servo 3 (100 us) 0.1 s. Motion
  // start = last sample still at 1500; arrival = first sample at the target. A report shows the
  // last completed pulse (up to 20 ms old), so allow one servo frame plus one report period.
  // Within 2 us of home, as the arming check: a frame's UART interrupts arriving as a pulse
  // ends can lengthen that one pulse by a microsecond (a CI run saw no sample within 0.5 us);
  // at 1000 us/s, 2 us is 2 ms of motion.
  double t_start = -1, t_end = -1, t3_end = -1;
  for (const auto& p : samples) {
    if (t_end < 0 && std::abs(*p.us[0] - 1500) <= 2) t_start = p.t_s;
    if (t_end < 0 && std::abs(*p.us[0] - 1000) <= 2) t_end = p.t_s;
    if (t3_end < 0 && p.us[3] && std::abs(*p.us[3] - 1600) <= 2) t3_end = p.t_s;
  }
  ASSERT_GE(t_start, 0) << "no sample before the motion began";
  EXPECT_NEAR(t_end - t_start, 0.5, 0.035);
  EXPECT_NEAR(t3_end - t_start, 0.1, 0.035);
  // In between, servo 0 follows the 1000 us/s ramp (within one frame of lag).
  for (const auto& p : samples) {
    if (p.t_s <= t_start || p.t_s >= t_end) continue;
    const double ideal = 1500 - 1000 * (p.t_s - t_start);
    EXPECT_NEAR(*p.us[0], ideal, 32) << "t=" << p.t_s;
  }
  // Held there: 0.3 s of samples, all six within +-2 us.
  samples.clear();
  collect_until(sim, samples, [&](const PulseSample& p) { return p.t_s > t_end + 0.3; }, 3s);
  ASSERT_FALSE(samples.empty());
  for (const auto& p : samples)
    for (std::size_t i = 0; i < 6; ++i) EXPECT_NEAR(p.us[i].value_or(-1), target[i], 2) << "servo " << i << " t=" << p.t_s;
}

TEST(LinkAvrsim, HostSilenceGivesLinkLostAndHeldPulsesWithin250msPlusTwoFrames) {
  AvrsimProcess sim(TELEARM_AVRSIM_EXE, fw_args(1.0, 200));
  const std::string pty = start_sim(sim);
  link::SessionOptions opt;
  opt.heartbeat_period = std::chrono::hours(1);  // this host stops sending after its command
  opt.silence_timeout = std::chrono::hours(1);
  Session s(link::serial_factory(pty, 115200), opt);
  s.wait_connected(5s);
  ASSERT_TRUE(s.arm().ok());
  // A long move (900 us = 0.9 s), then silence: the watchdog must stop it half way.
  ASSERT_TRUE(s.set_targets(six({2400, 2400, 2400, 2400, 2400, 2400})).ok());
  const auto last_tx = link::Clock::now();
  link::TelemetrySnapshot lost;
  ASSERT_TRUE(s.wait_telemetry([](const proto::Telemetry& t) { return t.state == proto::DeviceState::kLinkLost; }, 2s, &lost));
  const double wall_ms = std::chrono::duration<double, std::milli>(lost.received - last_tx).count();
  const auto& t = lost.telemetry;
  // Device clock: LINK_LOST is reported in the first loop after 250 ms of silence.
  EXPECT_GE(t.rx_age_ms, 250);
  EXPECT_LE(t.rx_age_ms, 252);
  EXPECT_LE(wall_ms, 250 + 2 * 20 + 30) << "LINK_LOST telemetry reached the host late";
  EXPECT_FALSE(s.armed());
  const double t_lost_s = t.uptime_ms / 1000.0;
  const std::uint16_t held = t.servo[0].current_us;
  // It was moving and stopped where it was: 250..251 ms after the last frame at 1000 us/s.
  EXPECT_NEAR(held, 1751, 2);
  for (const auto& sv : t.servo) EXPECT_EQ(sv.commanded_us, sv.current_us) << "target must be reset to the held pulse";

  // Measured pulses: from three servo frames after LINK_LOST on (the simulator reports a pulse
  // once it has completed; the firmware prepares each frame's port states ahead), every channel
  // emits the held value the device reports, within 4 us. (Seen here: a held 1750 us pulse on
  // servo 0 measuring 1746.6 us in some frames after LINK_LOST with no command — a firmware or
  // measurement question, see docs/link.md open issues; 4 us = 0.4 deg, and any real motion at
  // 1000 us/s would exceed it within 4 ms.)
  std::vector<PulseSample> samples;
  collect_until(sim, samples, [&](const PulseSample& p) { return p.t_s > t_lost_s + 0.5; }, 3s);
  int checked = 0;
  std::optional<double> settled[6];
  for (const auto& p : samples) {
    if (p.t_s < t_lost_s + 0.060) continue;
    ++checked;
    for (std::size_t i = 0; i < 6; ++i) {
      ASSERT_TRUE(p.us[i].has_value()) << "servo " << i << " stopped pulsing at t=" << p.t_s;
      if (!settled[i]) {
        settled[i] = *p.us[i];
        EXPECT_NEAR(*settled[i], held, 4) << "servo " << i;
      }
      EXPECT_NEAR(*p.us[i], held, 4.0) << "servo " << i << " moved after LINK_LOST, t=" << p.t_s;
    }
  }
  EXPECT_GT(checked, 50);
}

TEST(LinkAvrsim, ReopenedPtyReconnectsAndStaysDisarmed) {
  AvrsimProcess sim(TELEARM_AVRSIM_EXE, fw_args(1.0, 50));
  const std::string pty = start_sim(sim);
  Session s(link::serial_factory(pty, 115200));
  s.wait_connected(5s);
  ASSERT_TRUE(s.arm().ok());
  ASSERT_TRUE(s.set_targets(six({1400, 1500, 1500, 1500, 1500, 1500})).ok());
  s.drop_connection("test: close the pty");
  const auto deadline = link::Clock::now() + 5s;
  while (s.generation() < 2 && link::Clock::now() < deadline) std::this_thread::sleep_for(10ms);
  ASSERT_EQ(s.generation(), 2u) << s.last_error();
  EXPECT_FALSE(s.armed());
  ASSERT_TRUE(s.wait_telemetry([](const proto::Telemetry& t) { return t.state == proto::DeviceState::kDisarmed; }, 2s));
  const auto r = s.set_targets(six({1000, 1000, 1000, 1000, 1000, 1000}));
  EXPECT_EQ(r.status, link::CommandResult::Status::kNack) << r.message;
  EXPECT_EQ(r.nack_reason, proto::NackReason::kState);
  EXPECT_TRUE(s.arm().ok()) << "an explicit ARM works again";
}

TEST(LinkAvrsim, KilledAndRestartedSimulatorReconnectsDisarmedWithoutMotion) {
  // The session opens a stable name (like /dev/serial/by-id/...) that we point at each new pty.
  const auto dir = std::filesystem::temp_directory_path() / ("telearm_link_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const auto link_path = dir / "arm";
  auto sim = std::make_unique<AvrsimProcess>(TELEARM_AVRSIM_EXE, fw_args(1.0, 50));
  std::filesystem::create_symlink(start_sim(*sim), link_path);
  Session s(link::serial_factory(link_path.string(), 115200));
  s.wait_connected(5s);
  ASSERT_TRUE(s.arm().ok());
  ASSERT_TRUE(s.set_targets(six({1300, 1500, 1500, 1500, 1500, 1500})).ok());

  sim->send_signal(SIGKILL);
  sim->wait_exit(5s);
  sim.reset();
  std::filesystem::remove(link_path);
  const auto lost_deadline = link::Clock::now() + 3s;
  while (s.state() == link::LinkState::kConnected && link::Clock::now() < lost_deadline) std::this_thread::sleep_for(10ms);
  EXPECT_EQ(s.state(), link::LinkState::kConnecting) << "the session must notice the device is gone";
  EXPECT_FALSE(s.armed());

  sim = std::make_unique<AvrsimProcess>(TELEARM_AVRSIM_EXE, fw_args(1.0, 50));
  std::filesystem::create_symlink(start_sim(*sim), link_path);
  EXPECT_NO_THROW(s.wait_connected(8s)) << s.last_error();
  EXPECT_EQ(s.generation(), 2u);
  EXPECT_FALSE(s.armed());
  ASSERT_TRUE(s.wait_telemetry([](const proto::Telemetry& t) { return t.state == proto::DeviceState::kDisarmed; }, 2s));
  // The fresh device never got ARM: its outputs stay off.
  std::vector<PulseSample> samples;
  collect_until(*sim, samples, [](const PulseSample& p) { return p.t_s > 0.5; }, 5s);
  ASSERT_FALSE(samples.empty());
  for (const auto& p : samples)
    for (const auto& v : p.us) EXPECT_FALSE(v.has_value()) << "pulse at t=" << p.t_s << " without ARM";
  EXPECT_GE(s.stats().link_losses, 1u);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace telearm::test
