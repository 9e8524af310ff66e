// link_corruption_avrsim_test.cpp — 100k host frames through a corrupting pty proxy into the
// real firmware in simavr (flat out, --speed 0), with a Session streaming SET_TARGETS on the
// other side (label integration). About half the host frames are corrupted (seeded: bit flips,
// byte bursts, drops, truncations, splices; plus duplicates and junk that leave them intact), and
// a fifth of the device's replies. Pass criteria:
//  1. Acceptance accounting: the device's good-frame counter equals (within 3, see below) the
//     frames a shadow copy of the parser finds in exactly the bytes the device was sent; every one
//     of those is byte-identical to a frame the host sent. A corrupted frame passing the CRC would show
//     here; one that decodes as a command fails the test outright. No RX overrun.
//  2. Measured pulses never leave the commanded path. The host moves through a sequence of
//     target vectors and only moves on after telemetry shows the previous one reached and a
//     stop-and-wait ACK has flushed the FIFO pipe, so the only legal measured values of a servo
//     lie on the straight segments between consecutive commanded targets, visited in order and
//     monotonically (rate-limited intermediates), within the pulse jitter of a saturated UART.
//     Servos the host never addresses must hold their armed pulse.
//  3. The device is never disarmed or e-stopped by corrupted bytes.
#include <gtest/gtest.h>

#include <cstdlib>
#include <signal.h>

#include <algorithm>
#include <deque>
#include <iostream>
#include <random>
#include <thread>

#include "link_corrupting_proxy.hpp"
#include "link_test_support.hpp"
#include "telearm/link/serial_transport.hpp"
#include "telearm/link/session.hpp"

namespace telearm::test {
namespace {

namespace proto = telearm::protocol;
using link::CommandResult;

constexpr std::uint64_t kSeed = 20261213;
// 100k frames take 90-200 s of flat-out simulation on this machine; CI runs 20k (about a
// fifth of the time), TELEARM_LINK_CORRUPT_FRAMES=100000 runs the full count.
const std::uint64_t kHostFrames = std::getenv("TELEARM_LINK_CORRUPT_FRAMES")
                                      ? std::strtoull(std::getenv("TELEARM_LINK_CORRUPT_FRAMES"), nullptr, 10)
                                      : 20000;
// Pulse widths jitter by up to ~4 us while the UART is saturated in both directions (RX/TX
// interrupts delay the servo compare interrupt); 5 us = 0.5 deg. A wrong target acting for 5 ms
// or more would show; the exact check on acceptance is the frame accounting.
constexpr double kTolUs = 5.0;
constexpr std::size_t kServos = 2;  // SET_TARGETS for servos 0 and 1 (11 bytes), the rest hold

struct PathChecker {
  std::vector<double> waypoints;  // consecutive duplicates removed
  std::size_t seg = 1;
  double progress = 0;  // along the current segment, in us from its start
  int violations = 0;
  std::string first_violation;

  void add_target(double t) {
    if (waypoints.empty() || waypoints.back() != t) waypoints.push_back(t);
  }
  bool on_segment(std::size_t s, double v, double min_progress) const {
    const double a = waypoints[s - 1], b = waypoints[s];
    if (v < std::min(a, b) - kTolUs || v > std::max(a, b) + kTolUs) return false;
    const double p = (b >= a) ? v - a : a - v;
    return p >= min_progress - kTolUs;
  }
  void check(double t_s, double v) {
    if (waypoints.size() < 2) {
      if (std::abs(v - waypoints.front()) > kTolUs) fail(t_s, v);
      return;
    }
    if (on_segment(seg, v, progress)) {
      const double p = (waypoints[seg] >= waypoints[seg - 1]) ? v - waypoints[seg - 1] : waypoints[seg - 1] - v;
      progress = std::clamp(std::max(progress, p), 0.0, std::abs(waypoints[seg] - waypoints[seg - 1]));
      return;
    }
    // Moved on to the next segment(s): only once clearly away from the end of this one, so the
    // measurement noise of a held pulse never advances the checker.
    for (std::size_t s = seg + 1; s < waypoints.size() && s <= seg + 2; ++s) {
      if (on_segment(s, v, 0) && std::abs(v - waypoints[s - 1]) > kTolUs) {
        seg = s;
        progress = (waypoints[s] >= waypoints[s - 1]) ? v - waypoints[s - 1] : waypoints[s - 1] - v;
        return;
      }
      if (std::abs(v - waypoints[s - 1]) <= kTolUs) return;  // at a waypoint: stays ambiguous until it leaves
    }
    fail(t_s, v);
  }
  void fail(double t_s, double v) {
    if (violations++ == 0) {
      first_violation = "t=" + std::to_string(t_s) + " s: " + std::to_string(v) + " us, segment " +
                        std::to_string(waypoints[seg - 1]) + " -> " + std::to_string(waypoints[seg]);
    }
  }
};

TEST(LinkCorruption, CorruptedFramesNeverMoveAServoOffTheCommandedPath) {
  AvrsimProcess sim(TELEARM_AVRSIM_EXE, {"--elf", TELEARM_FIRMWARE_ELF, "--speed", "0", "--report-hz", "100"});
  const std::string pty = start_sim(sim);
  const double host_rate = std::getenv("TELEARM_LINK_HOST_RATE") ? std::atof(std::getenv("TELEARM_LINK_HOST_RATE")) : 0.5;
  CorruptingPtyProxy proxy(pty, kSeed, host_rate, host_rate * 0.4);

  // Pulses are collected on their own thread so the simulator never drops reports meanwhile.
  std::mutex samples_mu;
  std::vector<PulseSample> samples;
  std::atomic<bool> stop_reader{false};
  std::optional<nlohmann::json> stop_event;
  std::thread reader([&] {
    while (!stop_reader) {
      auto j = sim.next_json(200ms);
      if (!j) continue;
      if (j->value("event", "") == "stop") {
        stop_event = *j;
        break;
      }
      if (auto s = to_sample(*j)) {
        std::lock_guard lock(samples_mu);
        samples.push_back(*s);
      }
    }
  });

  link::SessionOptions opt;
  // Streaming, as teleoperation does: a lost SET_TARGETS is not retransmitted (the next one
  // supersedes it) so the window never clogs with stale targets; retransmission has its own
  // unit tests. Control requests below are retried by the test instead.
  opt.max_in_flight = 64;
  opt.retransmit_floor = 4ms;
  opt.max_tries = 1;
  opt.silence_timeout = 5s;
  opt.heartbeat_period = 20ms;  // simulated time runs ~3x faster than the wall clock here
  opt.command_timeout = 3s;
  auto session = std::make_unique<link::Session>(link::serial_factory(proxy.host_path(), 115200), opt);
  link::Session& s = *session;
  ASSERT_NO_THROW(s.wait_connected(20s));
  // Simulated time runs unpaced here, several times the wall clock on an idle machine; a host
  // thread descheduled for ~100 ms on a loaded one would starve the 250 ms watchdog, which is
  // not what this test is about. The longest watchdog (through CONFIG_SET, itself over the corrupted
  // link) keeps it about corruption; the watchdog has its own test.
  proto::DeviceConfig cfg{};
  for (int i = 0; i < 20; ++i) {
    try {
      cfg = s.get_config();
      break;
    } catch (const link::LinkError&) {
    }
  }
  ASSERT_EQ(cfg.watchdog_ms, 250);
  cfg.watchdog_ms = proto::kWatchdogMaxMs;  // 10 s
  CommandResult configured;
  for (int i = 0; i < 20 && !(configured = s.set_config(cfg)).ok(); ++i) {}
  ASSERT_TRUE(configured.ok()) << configured.message;
  CommandResult armed;
  for (int i = 0; i < 20 && !(armed = s.arm()).ok(); ++i) {}
  ASSERT_TRUE(armed.ok()) << armed.message;

  PathChecker path[kServos];
  for (auto& p : path) p.add_target(1500);  // ARM holds the home pulse
  std::mt19937 rng(kSeed);
  std::uniform_int_distribution<int> step(0, 8);  // 1300..1700 in 50 us steps (no 0xA5 bytes)
  int phases = 0, state_nacks = 0, unexpected_state_nacks = 0, other_nacks = 0, failed = 0;
  std::uint64_t sent = 0;
  int rearms = 0;
  // The device may report LINK_LOST after a stall of the simulator's input path (seen under a
  // saturated link: simulated time ran on for seconds while no byte entered the UART). Holding
  // is the safe reaction and not a corruption effect; the test then re-arms explicitly, as an
  // operator would, and the path check still applies (ARM holds the pulse where it stopped).
  // Likewise a stall long enough for the session to give the device up (5 s of silence) ends in a
  // reconnect, after which the session has DISARMED the device on purpose (it never re-arms by
  // itself); that too is re-armed explicitly. DISARMED without a reconnect would be a failure.
  std::uint64_t armed_generation = s.generation();
  int reconnect_rearms = 0;
  auto rearm = [&] {
    ++rearms;
    CommandResult a;
    for (int i = 0; i < 50 && !(a = s.arm()).ok(); ++i) {}
    if (a.ok()) armed_generation = s.generation();
    return a.ok();
  };
  auto needs_rearm = [&](proto::DeviceState st) {
    if (st == proto::DeviceState::kLinkLost) return true;
    if (st == proto::DeviceState::kDisarmed && s.generation() != armed_generation) {
      ++reconnect_rearms;
      return true;
    }
    return false;
  };
  auto settle = [&](std::deque<std::future<CommandResult>>& q, bool all) {
    while (!q.empty() && (all || q.front().wait_for(0s) == std::future_status::ready)) {
      const CommandResult r = q.front().get();
      q.pop_front();
      if (r.status == CommandResult::Status::kNack) {
        if (r.nack_reason != proto::NackReason::kState) ++other_nacks;
        else if (r.nack_detail == static_cast<std::uint8_t>(proto::DeviceState::kLinkLost) ||
                 (r.nack_detail == static_cast<std::uint8_t>(proto::DeviceState::kDisarmed) &&
                  s.generation() != armed_generation)) ++state_nacks;
        else ++unexpected_state_nacks;
      } else if (!r.ok()) {
        ++failed;
      }
    }
  };
  while (proxy.counts().host_frames < kHostFrames && unexpected_state_nacks == 0) {
    proto::SetTargets t;
    t.count = kServos;
    for (std::size_t i = 0; i < kServos; ++i) t.target_us[i] = static_cast<std::uint16_t>(1300 + 50 * step(rng));
    for (std::size_t i = 0; i < kServos; ++i) path[i].add_target(t.target_us[i]);
    ++phases;
    std::deque<std::future<CommandResult>> q;
    const auto phase_deadline = link::Clock::now() + 20s;
    for (;;) {
      q.push_back(s.submit_targets(t));
      ++sent;
      settle(q, false);
      const auto tel = s.telemetry();
      bool there = tel.has_value();
      for (std::size_t i = 0; there && i < kServos; ++i)
        there = tel->telemetry.servo[i].current_us == t.target_us[i] && tel->telemetry.servo[i].commanded_us == t.target_us[i];
      if (there || link::Clock::now() > phase_deadline) break;
      if (tel && needs_rearm(tel->telemetry.state) && !rearm()) break;
    }
    settle(q, true);
    // Flush: one acknowledged frame after everything else of this phase. The pipe is FIFO, so
    // once it is ACKed no older frame of this phase can still reach the device.
    CommandResult flush;
    const auto flush_deadline = link::Clock::now() + 60s;  // rides out a simulator stall (docs/link.md)
    while (!(flush = s.set_targets(t)).ok() && link::Clock::now() < flush_deadline) {
      if (flush.status == CommandResult::Status::kNack && flush.nack_reason == proto::NackReason::kState &&
          needs_rearm(static_cast<proto::DeviceState>(flush.nack_detail)))
        rearm();
    }
    if (std::getenv("TELEARM_LINK_DEBUG")) {
      const auto dc = proxy.counts();
      const auto dt = proxy.device_telemetry();
      std::cerr << "phase " << phases << " frames " << dc.host_frames << " sent " << sent << " sim_ms "
                << (dt ? dt->uptime_ms : 0) << " flush " << flush.message << " retx " << s.stats().retransmits << " rtt p50 " << s.stats().rtt.p50_ms
                << " p99 " << s.stats().rtt.p99_ms << " max " << s.stats().rtt.max_ms << " timeouts " << s.stats().timeouts
                << " losses " << s.stats().link_losses << "\n";
    }
    if (!flush.ok()) {
      // Diagnostics for a stalled link: which direction stopped (see docs/link.md, open issues).
      const auto hs = s.stats();
      const auto dc = proxy.counts();
      const auto dt = proxy.device_telemetry();
      const auto ht = s.telemetry();
      ADD_FAILURE() << "phase " << phases << ": " << flush.message << "; host received " << hs.frames_received
                    << " frames, last telemetry "
                    << (ht ? std::chrono::duration<double>(link::Clock::now() - ht->received).count() : -1.0)
                    << " s ago; proxy saw " << dc.device_frames << " device frames; device uptime "
                    << (dt ? dt->uptime_ms : 0) << " ms, rx_age " << (dt ? dt->rx_age_ms : 0) << " ms, good "
                    << (dt ? dt->good_frames : 0) << ", state " << (dt ? link::to_string(dt->state) : "?");
      break;
    }
  }
  proxy.set_corrupting(false);
  CommandResult disarmed;
  for (int i = 0; i < 10 && !(disarmed = s.disarm()).ok(); ++i) {}
  const auto host_stats = s.stats();
  session.reset();                      // the host is silent from here on
  std::this_thread::sleep_for(300ms);   // several telemetry periods of simulated time
  sim.send_signal(SIGINT);              // its "stop" line has the bridge's byte counters
  for (int i = 0; i < 100 && !stop_event; ++i) std::this_thread::sleep_for(20ms);
  stop_reader = true;
  reader.join();
  // The proxy holds the simulator's pty open from start to end, so the simulator must never
  // have dropped device output for want of a host.
  const std::uint64_t dropped_no_host = stop_event ? stop_event->value("bytes_dropped_no_host", 0ull) : 0;
  const std::uint64_t dropped_overflow = stop_event ? stop_event->value("bytes_dropped_overflow", 0ull) : 0;
  std::cout << "[ corruption ] simulator stop: " << (stop_event ? stop_event->dump() : std::string("none")) << "\n";

  const ProxyCounts c = proxy.counts();
  const auto tel = proxy.device_telemetry();
  ASSERT_TRUE(tel.has_value());
  std::cout << "[ corruption ] host frames " << c.host_frames << " (corrupted " << c.host_corrupted << ": flips " << c.flips
            << ", bursts " << c.bursts << ", drops " << c.drops << ", truncations " << c.truncations << ", splices "
            << c.splices << "; intact-but-disturbed: duplicates " << c.duplicates << ", junk runs " << c.junk_runs
            << "), intact delivered " << c.host_intact_delivered << "; device frames " << c.device_frames
            << " (corrupted " << c.device_corrupted << ")\n"
            << "[ corruption ] device good " << tel->good_frames << ", crc errors " << tel->crc_errors << ", framing errors "
            << tel->framing_errors << ", overruns " << tel->overruns
            << "; host retransmits " << host_stats.retransmits << ", timeouts " << host_stats.timeouts << ", host crc errors "
            << host_stats.host_crc_errors << ", phases " << phases << ", SET_TARGETS submitted " << sent << ", nacks (state "
            << state_nacks << " link-lost, " << unexpected_state_nacks << " other state, " << other_nacks << " other), re-arms after LINK_LOST or reconnect "
            << rearms << " (after reconnect " << reconnect_rearms << ", session link losses " << host_stats.link_losses << ")" << ", failed " << failed << ", sim time " << tel->uptime_ms / 1000.0
            << " s\n";

  EXPECT_EQ(dropped_no_host, 0u) << "telearm-avrsim dropped device output for want of a host, yet the proxy held its pty open";
  EXPECT_EQ(dropped_overflow, 0u) << "telearm-avrsim dropped device output because its reader fell behind";
  EXPECT_GE(c.host_frames, kHostFrames);
  EXPECT_GE(c.host_corrupted, kHostFrames / 3);
  EXPECT_EQ(unexpected_state_nacks, 0) << "the device was DISARMED or in ESTOP during the run";
  EXPECT_EQ(c.device_states_seen_mask & (1ull << static_cast<unsigned>(proto::DeviceState::kEstop)), 0u) << "ESTOP was reported";
  EXPECT_LE(rearms, 10) << "the link stalled too often for this run to mean much";
  EXPECT_EQ(tel->overruns, 0u);
  std::cout << "[ corruption ] shadow parser frames " << c.shadow_frames << " (host frames " << c.shadow_host_frames
            << "), collisions " << c.collisions
            << " (harmful " << c.harmful_collisions << ") " << c.collision_log << "\n";
  // Exact: the device accepted precisely the frames an independent parse of the bytes it was
  // sent yields (nothing lost, nothing extra), and each of those is byte-identical to a frame the
  // host sent. A CRC-32C collision (a corrupted frame passing, ~2^-32 per corrupt candidate) would
  // show as a collision; one that decodes as a command would fail the test outright.
  // The shadow parser has no 10 ms inter-byte abandon (the firmware's, driven by its clock), so
  // where a truncated frame meets a pause the two may resolve a candidate differently: allow 3.
  EXPECT_NEAR(static_cast<double>(tel->good_frames), static_cast<double>(c.shadow_frames), 3.0);
  EXPECT_EQ(c.shadow_frames, c.shadow_host_frames + c.collisions);
  EXPECT_EQ(c.harmful_collisions, 0u) << c.collision_log;
  EXPECT_LE(c.collisions, 3u) << c.collision_log;
  // Intact deliveries are found, give or take the reconstruction artifacts described above.
  EXPECT_NEAR(static_cast<double>(c.shadow_host_frames), static_cast<double>(c.host_intact_delivered), 20.0);
  EXPECT_GT(tel->crc_errors + tel->framing_errors, c.host_corrupted / 2) << "corruption did not reach the device";
  EXPECT_GT(host_stats.timeouts, 1000u) << "lost frames must have been noticed";
  EXPECT_GT(host_stats.host_crc_errors, 100u);
  EXPECT_TRUE(disarmed.ok()) << disarmed.message;

  // Path check over every measured sample after the first pulse appeared (ARM).
  std::size_t checked = 0;
  int hold_violations = 0;
  std::string first_hold_violation;
  double t_armed = -1;
  for (const auto& p : samples) {
    if (!p.us[0]) continue;
    if (t_armed < 0) t_armed = p.t_s;
    if (p.t_s < t_armed + 0.05) continue;  // outputs switch on mid-frame: skip the first frames
    ++checked;
    if (std::getenv("TELEARM_LINK_DEBUG") && path[0].violations == 1 && path[0].first_violation.find("dumped") == std::string::npos) {
      path[0].first_violation += " dumped";
      std::cerr << "waypoints servo 0:";
      for (auto w : path[0].waypoints) std::cerr << " " << w;
      std::cerr << "\nsamples:";
      for (const auto& q : samples) if (q.t_s > p.t_s - 1.0 && q.t_s < p.t_s + 0.2) std::cerr << " " << q.t_s << ":" << q.us[0].value_or(-1);
      std::cerr << "\n";
    }
    for (std::size_t i = 0; i < kServos; ++i) path[i].check(p.t_s, *p.us[i]);
    for (std::size_t i = kServos; i < 6; ++i)
      if (!p.us[i] || std::abs(*p.us[i] - 1500) > kTolUs) {
        if (hold_violations++ == 0)
          first_hold_violation = "servo " + std::to_string(i) + " at t=" + std::to_string(p.t_s) + ": " +
                                 std::to_string(p.us[i].value_or(-1));
      }
  }
  std::cout << "[ corruption ] pulse samples checked " << checked << ", waypoints " << path[0].waypoints.size() << "\n";
  EXPECT_GT(checked, 1000u);
  EXPECT_EQ(hold_violations, 0) << "an unaddressed servo moved: " << first_hold_violation;
  for (std::size_t i = 0; i < kServos; ++i) {
    EXPECT_EQ(path[i].violations, 0) << "servo " << i << ": " << path[i].first_violation;
    EXPECT_EQ(path[i].seg, path[i].waypoints.size() - 1) << "servo " << i << " did not follow the path to its end";
  }
}

}  // namespace
}  // namespace telearm::test
