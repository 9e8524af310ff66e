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
  }
  EXPECT_EQ(sink.errors().size(), 0u);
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
