// The potentiometer leader end to end: the real leader firmware (telearm_fw_leader.elf) in
// simavr, its ADC pins set through telearm-avrsim's --adc-pty, read back by PotLeader over the
// simulator's pty. Known angles within one ADC count at >= 100 samples/s; a moving leader
// followed; the simulator killed; a follower firmware refused; corrupted frames counted, not fatal.
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include "link_corrupting_proxy.hpp"
#include "telearm/input/pot_leader.hpp"
#include "telearm/link/serial_transport.hpp"
#include "telearm/link/simulated_arm.hpp"

namespace ti = telearm::input;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

namespace {

// Records what the device hands over; tests wait on conditions with deadlines.
class RecordingSink : public ti::Sink {
 public:
  struct Received {
    ti::JointSample sample;
    Clock::time_point at;
  };

  void joints(const ti::JointSample& s) noexcept override {
    std::lock_guard lock(mu_);
    samples_.push_back({s, Clock::now()});
    cv_.notify_all();
  }
  void orientation(const ti::OrientationSample&) noexcept override {
    std::lock_guard lock(mu_);
    ++orientations_;
    cv_.notify_all();
  }
  void device_error(std::string_view what) noexcept override {
    std::lock_guard lock(mu_);
    errors_.emplace_back(what);
    samples_at_error_.push_back(samples_.size());
    cv_.notify_all();
  }

  // Waits until pred(samples, errors) holds; false at the deadline.
  template <class Pred>
  bool wait_for(std::chrono::milliseconds timeout, Pred pred) {
    std::unique_lock lock(mu_);
    return cv_.wait_for(lock, timeout, [&] { return pred(samples_, errors_); });
  }
  std::vector<Received> samples() const {
    std::lock_guard lock(mu_);
    return samples_;
  }
  std::vector<std::string> errors() const {
    std::lock_guard lock(mu_);
    return errors_;
  }
  std::vector<std::size_t> samples_at_error() const {
    std::lock_guard lock(mu_);
    return samples_at_error_;
  }
  int orientations() const {
    std::lock_guard lock(mu_);
    return orientations_;
  }

 private:
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::vector<Received> samples_;
  std::vector<std::string> errors_;
  std::vector<std::size_t> samples_at_error_;
  int orientations_ = 0;
};

ti::PotLeaderSimOptions sim_options() {
  ti::PotLeaderSimOptions o;
  o.avrsim_exe = TELEARM_AVRSIM_EXE;
  o.leader_elf = TELEARM_LEADER_FIRMWARE_ELF;
  return o;
}

// Every joint within one ADC count (the calibration's resolution) of `want`, and the gripper
// within one count of its travel.
bool matches(const ti::PotLeaderCalibration& cal, const ti::JointSample& s, const std::vector<double>& want, double gripper) {
  if (s.count != static_cast<int>(want.size())) return false;
  for (std::size_t i = 0; i < want.size(); ++i) {
    if (std::abs(s.q[i] - want[i]) > std::abs(cal.joints[i].rad_per_count) + 1e-12) return false;
  }
  const double g_step = 1.0 / std::abs(cal.gripper->open_counts - cal.gripper->closed_counts);
  return s.has_gripper && std::abs(s.gripper_open - gripper) <= g_step + 1e-12;
}

}  // namespace

TEST(PotLeaderAvrsim, ReadsKnownAnglesWithinOneCountAtOver100Hz) {
  const auto cal = ti::default_pot_leader_calibration();
  ti::PotLeaderSim sim(cal, sim_options());
  const std::vector<double> want = {0.3, -0.5, 1.0, -1.2, 0.05};
  sim.set_angles(want, 0.25);
  auto leader = sim.make_device();
  RecordingSink sink;
  leader->start(sink);
  EXPECT_NE(leader->describe().find("telearm-leader 0.1.0"), std::string::npos) << leader->describe();

  // The first sample at the pose, then at least 1 s of samples after it.
  std::size_t first = 0;
  ASSERT_TRUE(sink.wait_for(5s, [&](const auto& s, const auto&) {
    for (std::size_t i = 0; i < s.size(); ++i)
      if (matches(cal, s[i].sample, want, 0.25)) return (first = i), true;
    return false;
  })) << "no sample at the pose that was set";
  ASSERT_TRUE(sink.wait_for(10s, [&](const auto& s, const auto&) {
    return s.size() > first + 1 && s.back().at - s[first].at >= 1100ms;
  }));
  leader->stop();
  const auto got = sink.samples();
  std::size_t n = 0;
  for (std::size_t i = first; i < got.size(); ++i) {
    ++n;
    EXPECT_TRUE(matches(cal, got[i].sample, want, 0.25)) << "sample " << i << ": q0 " << got[i].sample.q[0];
  }
  const double wall_s = std::chrono::duration<double>(got.back().at - got[first].at).count();
  const double rate_hz = static_cast<double>(n - 1) / wall_s;
  // The device's own counter: how many it sent over the same stretch (lost ones included).
  const double sent = static_cast<double>(static_cast<std::uint16_t>(got.back().sample.device_seq - got[first].sample.device_seq));
  std::printf("pot leader: %zu samples in %.3f s wall = %.1f Hz (device counter: %.0f sent); lost %llu\n", n, wall_s,
              rate_hz, sent, static_cast<unsigned long long>(leader->lost_samples()));
  RecordProperty("sample_rate_hz", std::to_string(rate_hz));
  EXPECT_GE(wall_s, 1.0);
  EXPECT_GE(rate_hz, 100.0);
  EXPECT_EQ(leader->lost_samples(), 0u);
  EXPECT_EQ(sink.errors().size(), 0u) << sink.errors().front();
  EXPECT_EQ(sink.orientations(), 0);
  EXPECT_EQ(leader->stats().samples, got.size());
}

TEST(PotLeaderAvrsim, FollowsAMovingLeader) {
  const auto cal = ti::default_pot_leader_calibration();
  ti::PotLeaderSim sim(cal, sim_options());
  auto leader = sim.make_device();
  RecordingSink sink;
  leader->start(sink);
  std::mt19937 rng(20261218);
  std::uniform_real_distribution<double> q(-2.2, 2.2), g(0.0, 1.0);
  std::vector<double> previous(5, 0.0);
  double previous_grip = 0.5;
  for (int pose = 0; pose < 6; ++pose) {
    std::vector<double> want(5);
    for (auto& v : want) v = q(rng);
    const double grip = g(rng);
    const auto before = sink.samples().size();
    sim.set_angles(want, grip);
    // Followed: a sample at the new pose arrives (and stays: the next ones match too).
    std::size_t at = 0;
    ASSERT_TRUE(sink.wait_for(3s, [&](const auto& s, const auto&) {
      for (std::size_t i = before; i < s.size(); ++i)
        if (matches(cal, s[i].sample, want, grip)) return (at = i), true;
      return false;
    })) << "pose " << pose << " not followed";
    ASSERT_TRUE(sink.wait_for(3s, [&](const auto& s, const auto&) { return s.size() >= at + 10; }));
    const auto got = sink.samples();
    for (std::size_t i = at; i < at + 10; ++i) EXPECT_TRUE(matches(cal, got[i].sample, want, grip)) << "pose " << pose;
    // It really moved: the pose differs from the one before by more than a count somewhere.
    double moved = 0;
    for (std::size_t j = 0; j < 5; ++j) moved = std::max(moved, std::abs(want[j] - previous[j]));
    EXPECT_GT(moved, 10 * cal.joints[0].rad_per_count);
    previous = want;
    previous_grip = grip;
  }
  EXPECT_EQ(sink.errors().size(), 0u);
  // The ADC pty refuses a bad line with the reason, and the pots stay where they were.
  try {
    sim.set_millivolts(9, 100);
    ADD_FAILURE() << "channel 9 accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("refused: error: expected an ADC channel 0..7 in 'adc 9 100', got '9'"),
              std::string::npos) << e.what();
  }
  try {
    sim.set_millivolts(0, 5001);
    ADD_FAILURE() << "5001 mV accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("expected millivolts 0..5000 (AVcc)"), std::string::npos) << e.what();
  }
  const auto seen = sink.samples().size();
  ASSERT_TRUE(sink.wait_for(3s, [&](const auto& s, const auto&) { return s.size() >= seen + 10; }));
  EXPECT_TRUE(matches(cal, sink.samples().back().sample, previous, previous_grip)) << "a refused line moved a pot";
}

TEST(PotLeaderAvrsim, SimulatorKilledIsADeviceErrorAndSamplesStop) {
  const auto cal = ti::default_pot_leader_calibration();
  ti::PotLeaderSim sim(cal, sim_options());
  auto leader = sim.make_device();
  RecordingSink sink;
  leader->start(sink);
  ASSERT_TRUE(sink.wait_for(5s, [](const auto& s, const auto&) { return s.size() >= 20; }));
  ASSERT_EQ(::kill(sim.pid(), SIGKILL), 0);
  ASSERT_TRUE(sink.wait_for(5s, [](const auto&, const auto& e) { return !e.empty(); })) << "no device_error";
  const auto errors = sink.errors();
  EXPECT_NE(errors.front().find("link lost"), std::string::npos) << errors.front();
  EXPECT_NE(errors.front().find("no more samples"), std::string::npos) << errors.front();
  // The reader thread reports the loss and ends: once stop() has joined it, nothing can follow.
  leader->stop();
  EXPECT_EQ(sink.samples().size(), sink.samples_at_error().front());
  EXPECT_FALSE(leader->stats().connected);
  EXPECT_EQ(leader->stats().last_error, errors.back());
}

// The board unplugged and plugged in again: the leader reports the loss, reopens its port every
// reopen_interval, refuses what is not a leader on it (said once), and streams again from the
// leader that comes back. The "port" is the factory: nothing while unplugged, then a follower
// firmware, then a new leader simulator with its pots elsewhere.
TEST(PotLeaderAvrsim, UnpluggedAndPluggedInAgainItReopensTakesOnlyALeaderAndStreamsAgain) {
  const auto cal = ti::default_pot_leader_calibration();
  std::mutex port_mu;
  telearm::link::TransportFactory port;  // guarded by port_mu; empty: unplugged
  auto first = std::make_unique<ti::PotLeaderSim>(cal, sim_options());
  port = first->transport_factory();
  ti::PotLeaderOptions o;
  o.reopen_interval = 100ms;
  ti::PotLeader leader(
      [&]() -> std::unique_ptr<telearm::link::Transport> {
        std::lock_guard lock(port_mu);
        if (!port) throw telearm::link::TransportError("no such device (unplugged)");
        return port();
      },
      "/dev/ttyACM-test", cal, o);
  const std::vector<double> a{0.3, -0.2, 0.1, 0.0, 0.4};
  first->set_angles(a, 0.5);
  RecordingSink sink;
  leader.start(sink);
  ASSERT_TRUE(sink.wait_for(5s, [&](const auto& s, const auto&) { return !s.empty() && matches(cal, s.back().sample, a, 0.5); }));

  {
    std::lock_guard lock(port_mu);
    port = nullptr;
  }
  ASSERT_EQ(::kill(first->pid(), SIGKILL), 0);
  ASSERT_TRUE(sink.wait_for(5s, [](const auto&, const auto& e) {
    for (const auto& x : e)
      if (x.find("link lost") != std::string::npos) return true;
    return false;
  })) << "no device_error";
  std::string lost;
  for (const auto& x : sink.errors())
    if (x.find("link lost") != std::string::npos) lost = x;
  EXPECT_NE(lost.find("reopening every 100 ms"), std::string::npos) << lost;
  EXPECT_FALSE(leader.stats().connected);
  first.reset();
  const std::size_t before = sink.samples().size();

  // A follower board on the port: refused by its IDENTIFY, said once, no samples.
  telearm::link::SimulatedArmOptions fo;
  fo.avrsim_exe = TELEARM_AVRSIM_EXE;
  fo.firmware_elf = TELEARM_FIRMWARE_ELF;
  auto follower = std::make_shared<telearm::link::SimulatedArm>(fo);
  {
    std::lock_guard lock(port_mu);
    port = telearm::link::simulated_arm_factory(follower, 115200);
  }
  auto refusals = [](const std::vector<std::string>& e) {
    int n = 0;
    for (const auto& x : e) n += x.find("not a leader") != std::string::npos;
    return n;
  };
  ASSERT_TRUE(sink.wait_for(10s, [&](const auto&, const auto& e) { return refusals(e) >= 1; }));
  {
    std::lock_guard lock(port_mu);
    port = nullptr;
  }
  follower.reset();
  EXPECT_EQ(refusals(sink.errors()), 1) << "said once, not every 100 ms";
  EXPECT_EQ(sink.samples().size(), before);

  // The leader again, its pots elsewhere: streaming resumes with the new angles.
  ti::PotLeaderSim second(cal, sim_options());
  const std::vector<double> b{-0.4, 0.25, -0.1, 0.2, -0.3};
  second.set_angles(b, 0.2);
  {
    std::lock_guard lock(port_mu);
    port = second.transport_factory();
  }
  ASSERT_TRUE(sink.wait_for(15s, [&](const auto& s, const auto&) { return s.size() > before && matches(cal, s.back().sample, b, 0.2); }))
      << "no samples after the leader came back";
  EXPECT_TRUE(leader.stats().connected);
  EXPECT_NE(leader.describe().find("(telearm-leader "), std::string::npos) << leader.describe();
  for (const auto& x : sink.errors()) EXPECT_EQ(x.find("cannot open"), std::string::npos) << "unplugged is not an error each time: " << x;
  leader.stop();
}

TEST(PotLeaderAvrsim, RefusesAFollowerFirmware) {
  telearm::link::SimulatedArmOptions o;
  o.avrsim_exe = TELEARM_AVRSIM_EXE;
  o.firmware_elf = TELEARM_FIRMWARE_ELF;  // the follower arm controller
  auto arm = std::make_shared<telearm::link::SimulatedArm>(o);
  ti::PotLeader leader(telearm::link::simulated_arm_factory(arm, 115200), arm->pty(), ti::default_pot_leader_calibration());
  RecordingSink sink;
  try {
    leader.start(sink);
    leader.stop();
    FAIL() << "a follower was accepted as a leader";
  } catch (const std::runtime_error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("'telearm-fw' 0.1.0, not a leader"), std::string::npos) << m;
    EXPECT_NE(m.find("expected IDENTIFY name 'telearm-leader'"), std::string::npos) << m;
  }
  EXPECT_EQ(sink.samples().size(), 0u);
}

TEST(PotLeaderAvrsim, CorruptedFramesAreCountedAndSamplesContinue) {
  const auto cal = ti::default_pot_leader_calibration();
  ti::PotLeaderSim sim(cal, sim_options());
  const std::vector<double> want = {-0.7, 0.2, 0.9, 0.0, -1.5};
  sim.set_angles(want, 0.5);
  // Device -> host: 10 % of frames flipped, burst, truncated, spliced, duplicated or followed by junk.
  telearm::test::CorruptingPtyProxy proxy(sim.pty(), 7, 0.0, 0.10);
  proxy.set_corrupting(false);  // a clean handshake; the IDENTIFY retry would cope, but slower
  ti::PotLeader leader(telearm::link::serial_factory(proxy.host_path(), 115200), proxy.host_path(), cal);
  RecordingSink sink;
  leader.start(sink);
  proxy.set_corrupting(true);
  ASSERT_TRUE(sink.wait_for(10s, [](const auto& s, const auto& e) { return !e.empty() && s.size() >= 300; }));
  // Reported, and samples kept coming after the first report.
  const auto errors = sink.errors();
  EXPECT_NE(errors.front().find("corrupt frame(s) or junk run(s) skipped"), std::string::npos) << errors.front();
  EXPECT_NE(errors.front().find("samples continue"), std::string::npos) << errors.front();
  const auto at_first_error = sink.samples_at_error().front();
  ASSERT_TRUE(sink.wait_for(5s, [&](const auto& s, const auto&) { return s.size() >= at_first_error + 100; }));
  leader.stop();
  const auto c = proxy.counts();
  EXPECT_GT(c.device_corrupted + c.junk_runs, 0u);
  EXPECT_GT(leader.stats().errors, 0u);
  // Nothing corrupted got through as a sample: every one is at the pose (CRC-32C).
  const auto got = sink.samples();
  std::size_t at_pose = 0;
  for (const auto& r : got) at_pose += matches(cal, r.sample, want, 0.5);
  EXPECT_EQ(at_pose, got.size());
  EXPECT_GT(leader.lost_samples(), 0u);  // the corrupted LEADER_SAMPLEs never arrived
  std::printf("corrupting proxy: %llu device frames, %llu corrupted, %llu junk runs; leader: %zu samples, %llu lost, "
              "%llu errors reported\n",
              static_cast<unsigned long long>(c.device_frames), static_cast<unsigned long long>(c.device_corrupted),
              static_cast<unsigned long long>(c.junk_runs), got.size(),
              static_cast<unsigned long long>(leader.lost_samples()), static_cast<unsigned long long>(leader.stats().errors));
}

namespace {

namespace proto = telearm::protocol;

// Reads frames from `t` into `frames` until pred(frames) holds; false at the deadline.
template <class Pred>
bool read_frames_until(telearm::link::Transport& t, proto::FrameParser& parser, std::vector<proto::Frame>& frames,
                       std::chrono::milliseconds timeout, Pred pred) {
  const auto deadline = Clock::now() + timeout;
  std::uint8_t buf[512];
  while (!pred(frames)) {
    if (Clock::now() >= deadline) return false;
    const std::size_t n = t.read_some(buf, 20ms);
    for (std::size_t i = 0; i < n; ++i) {
      auto st = parser.feed(buf[i]);
      for (;;) {
        if (st == proto::ParseStatus::kFrame) frames.push_back(parser.frame());
        if (!parser.pending()) break;
        st = parser.poll();
      }
    }
  }
  return true;
}

template <class Msg>
void send(telearm::link::Transport& t, const Msg& m, std::uint8_t seq) {
  std::uint8_t buf[proto::kMaxFrameSize];
  const std::size_t n = proto::encode(m, seq, buf, sizeof buf);
  t.write(std::span<const std::uint8_t>(buf, n));
}

std::vector<proto::LeaderSample> leader_samples(const std::vector<proto::Frame>& frames) {
  std::vector<proto::LeaderSample> out;
  for (const auto& f : frames) {
    proto::LeaderSample s;
    if (proto::decode(f, s) == proto::DecodeStatus::kOk) out.push_back(s);
  }
  return out;
}

// The device clock of the latest TELEMETRY (0 if none yet).
std::uint32_t telemetry_uptime(const std::vector<proto::Frame>& frames) {
  std::uint32_t t = 0;
  for (const auto& f : frames) {
    proto::Telemetry m;
    if (proto::decode(f, m) == proto::DecodeStatus::kOk) t = m.uptime_ms;
  }
  return t;
}

}  // namespace

// The firmware side of the protocol, frame by frame: silent until the host talks, 200 Hz on the
// device's own 5 ms grid while it does, quiet again watchdog_ms (250) after its last frame, and
// ARM refused — the leader drives no servo.
TEST(PotLeaderAvrsim, FirmwareStreamsOnlyWhileTheHostTalksAndNeverArms) {
  ti::PotLeaderSim sim(ti::default_pot_leader_calibration(), sim_options());
  const std::array<int, 6> counts = {0, 1023, 100, 900, 511, 700};
  sim.set_counts(counts);
  auto t = sim.transport_factory()();
  proto::FrameParser parser;
  std::vector<proto::Frame> frames;
  // 300 ms of device time (its TELEMETRY clock) with a silent host: no LEADER_SAMPLE.
  ASSERT_TRUE(read_frames_until(*t, parser, frames, 5s, [](const auto& f) { return telemetry_uptime(f) >= 300; }));
  EXPECT_TRUE(leader_samples(frames).empty()) << "the leader streamed to a host that never spoke";

  // One HEARTBEAT, then silence: samples for ~250 ms, then none while 200 ms more pass.
  send(*t, proto::Heartbeat{}, 1);
  frames.clear();
  ASSERT_TRUE(read_frames_until(*t, parser, frames, 5s, [](const auto& f) {
    const auto s = leader_samples(f);
    return !s.empty() && telemetry_uptime(f) >= s.back().uptime_ms + 200;
  }));
  const auto s = leader_samples(frames);
  ASSERT_GE(s.size(), 2u);
  for (std::size_t i = 1; i < s.size(); ++i) {
    EXPECT_EQ(static_cast<std::uint16_t>(s[i].sample_seq - s[i - 1].sample_seq), 1) << i;
    EXPECT_EQ(s[i].uptime_ms - s[i - 1].uptime_ms, 5u) << i;  // the 200 Hz grid, in device time
  }
  for (const auto& m : s)
    for (int ch = 0; ch < 6; ++ch) EXPECT_EQ(m.counts[ch], counts[static_cast<std::size_t>(ch)]) << "channel " << ch;
  const std::uint32_t streamed_ms = s.back().uptime_ms - s.front().uptime_ms;
  EXPECT_GE(streamed_ms, 240u);  // watchdog_ms 250 after the HEARTBEAT, on the 5 ms grid
  EXPECT_LE(streamed_ms, 260u);

  // ARM: NACK state, and TELEMETRY keeps saying outputs off and DISARMED.
  send(*t, proto::Arm{}, 2);
  frames.clear();
  proto::Nack nack;
  ASSERT_TRUE(read_frames_until(*t, parser, frames, 5s, [&](const auto& f) {
    for (const auto& x : f)
      if (proto::decode(x, nack) == proto::DecodeStatus::kOk && nack.acked_seq == 2) return true;
    return false;
  }));
  EXPECT_EQ(nack.reason, proto::NackReason::kState);
  EXPECT_EQ(nack.acked_type, static_cast<std::uint8_t>(proto::MsgType::kArm));
  const std::uint32_t after_arm = telemetry_uptime(frames);
  ASSERT_TRUE(read_frames_until(*t, parser, frames, 5s, [&](const auto& f) { return telemetry_uptime(f) > after_arm + 60; }));
  for (const auto& x : frames) {
    proto::Telemetry m;
    if (proto::decode(x, m) != proto::DecodeStatus::kOk) continue;
    EXPECT_EQ(m.state, proto::DeviceState::kDisarmed);
    EXPECT_EQ(m.flags & proto::kTelemetryFlagOutputsOn, 0);
  }
}

// --adc-script: the pots move at the scripted simulated instants (device clock), and a bad
// script line stops the simulator with a message naming the line.
TEST(PotLeaderAvrsim, AdcScriptAppliesAtSimulatedTimes) {
  const auto dir = std::filesystem::temp_directory_path() / ("telearm-adcscript-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto script = dir / "pots.txt";
  std::ofstream(script) << "# t_ms ch mV\n0 0 1000\n\n1500 0 4000   # A0 to 818 counts\n1800 1 0\n";
  auto o = sim_options();
  o.extra_args = {"--adc-script", script.string()};
  ti::PotLeaderSim sim(ti::default_pot_leader_calibration(), o);
  auto leader = sim.make_device();
  RecordingSink sink;
  leader->start(sink);
  // Samples carry counts through the calibration; compare in counts (q / rad_per_count + 511.5).
  const double rpc = ti::default_pot_leader_calibration().joints[0].rad_per_count;
  auto counts = [&](const ti::JointSample& s, int ch) { return static_cast<int>(std::lround(s.q[static_cast<std::size_t>(ch)] / rpc + 511.5)); };
  ASSERT_TRUE(sink.wait_for(10s, [&](const auto& s, const auto&) { return !s.empty() && counts(s.back().sample, 1) == 0; }));
  leader->stop();
  // device_seq n was taken at device time (first uptime) + 5 n ms; find the switch points.
  const auto got = sink.samples();
  ASSERT_FALSE(got.empty());
  int before = 0, after = 0;
  for (const auto& r : got) {
    const int c0 = counts(r.sample, 0);
    if (c0 == 1000 * 1023 / 5000) ++before;
    else if (c0 == 4000 * 1023 / 5000) ++after;
    else ADD_FAILURE() << "A0 read " << c0 << " counts, expected 204 or 818";
  }
  EXPECT_GT(before, 0) << "connected after the first scripted change";
  EXPECT_GT(after, 0);
  // A0 changed about 300 ms (60 samples at 5 ms) before A1 did.
  std::size_t a0_switch = 0, a1_switch = 0;
  for (std::size_t i = 0; i < got.size(); ++i) {
    if (!a0_switch && counts(got[i].sample, 0) == 818) a0_switch = got[i].sample.device_seq;
    if (!a1_switch && counts(got[i].sample, 1) == 0) a1_switch = got[i].sample.device_seq;
  }
  EXPECT_NEAR(static_cast<double>(a1_switch) - static_cast<double>(a0_switch), 60.0, 1.0);

  const auto bad = dir / "bad.txt";
  std::ofstream(bad) << "0 0 1000\n100 9 2500\n";
  o.extra_args = {"--adc-script", bad.string()};
  try {
    ti::PotLeaderSim broken(ti::default_pot_leader_calibration(), o);
    ADD_FAILURE() << "a script with channel 9 was accepted";
  } catch (const std::runtime_error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(bad.string() + " line 2: expected an ADC channel 0..7"), std::string::npos) << m;
  }
  std::filesystem::remove_all(dir);
}
