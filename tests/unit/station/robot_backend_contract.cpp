// robot_backend_contract.cpp — one contract for every RobotBackend (robot_backend.hpp), run
// against each backend this binary was built for:
//   TELEARM_CONTRACT_SIM     `sim` (firmware core in-process; label unit)
//   TELEARM_CONTRACT_AVRSIM  `avrsim` (real firmware ELF in simavr) and `legacy:PTY` against the
//                            thesis controller re-created in simavr (label integration)
//   TELEARM_CONTRACT_BUS     `feetech:PTY` and `bussim:dynamixel` against telearm-bussim's
//                            emulated servos on a real pty (label integration)
// Cases that need a capability the backend lacks (telemetry, device e-stop, fault hooks) skip.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <thread>

#include "eventually.hpp"
#include "allocation_counter.hpp"
#include "telearm/station/robot_backend.hpp"

#if defined(TELEARM_CONTRACT_AVRSIM) || defined(TELEARM_CONTRACT_BUS)
#include "telearm/link/simulated_arm.hpp"
#endif

namespace telearm::station {
namespace {

using namespace std::chrono_literals;
using Pulses = std::array<double, kBackendChannels>;
using Clock = std::chrono::steady_clock;

constexpr double kFirmwareMinUs = 544, kFirmwareMaxUs = 2400;  // default limits (config_store.hpp)
constexpr double kMaxSpeedUsPerS = 1000;                       // default device-side rate limit

struct BackendCase {
  std::string name;
  // Whatever must outlive the backend (a simulator process) plus the backend, unconnected.
  std::function<std::pair<std::shared_ptr<void>, std::unique_ptr<RobotBackend>>()> make;
  std::chrono::milliseconds connect_timeout{5000};
  // Wait bounds are multiplied by this: simavr shares the CPU with the test and, on a loaded
  // machine, falls behind wall-clock time (every device-side time stretches with it).
  int slack = 1;
};

std::ostream& operator<<(std::ostream& os, const BackendCase& c) { return os << c.name; }

using telearm::testing::eventually;

std::string describe(const BackendStatus& s) {
  // Appends only: GCC 12 warns falsely (-Wrestrict) on "literal" + std::to_string(...).
  std::string out = to_string(s.device);
  out += s.outputs_on ? " outputs on, current" : " outputs off, current";
  auto num = [&](const char* label, double v) {
    out += label;
    out += std::to_string(static_cast<long>(v));
  };
  for (double v : s.current_us) num(" ", v);
  out += ", commanded";
  for (double v : s.commanded_us) num(" ", v);
  num(", gen ", static_cast<double>(s.generation));
  num(", sent ", static_cast<double>(s.targets_sent));
  num(", skipped ", static_cast<double>(s.targets_skipped));
  num(", refused ", static_cast<double>(s.targets_refused));
  num(", link frames sent ", static_cast<double>(s.link.frames_sent));
  return out;
}

class BackendContract : public ::testing::TestWithParam<BackendCase> {
 protected:
  void SetUp() override {
    auto [keep, backend] = GetParam().make();
    keep_ = std::move(keep);
    backend_ = std::move(backend);
    ASSERT_NE(backend_, nullptr);
    caps_ = backend_->capabilities();
    // Before connecting: a legacy controller's boot alone takes seconds.
    if (needs_hooks_ && backend_->test_hooks() == nullptr) GTEST_SKIP() << "no fault-injection hooks (no reconnecting link)";
    backend_->connect(GetParam().connect_timeout);
    // A telemetry device has reported at least once before the cases look at positions.
    if (caps_.telemetry) {
      ASSERT_TRUE(eventually([&] { return std::isfinite(backend_->status().telemetry_age_s); }, within(2s)));
    }
  }
  void TearDown() override {
    backend_.reset();  // before the simulator it talks to
    keep_.reset();
  }

  [[nodiscard]] std::chrono::milliseconds within(std::chrono::milliseconds t) const { return t * GetParam().slack; }

  // Pulse tolerance: telemetry reports whole µs; legacy reports whole degrees (10.3 µs each).
  [[nodiscard]] double tolerance_us() const { return caps_.telemetry ? 1.0 : 11.0; }

  bool reaches(const Pulses& target, std::chrono::milliseconds timeout) {
    return eventually([&] {
      const auto s = backend_->status();
      for (std::size_t i = 0; i < target.size(); ++i)
        if (std::abs(s.current_us[i] - target[i]) > tolerance_us()) return false;
      return true;
    }, timeout);
  }

  // A target a small step away from where the arm is (fast under the device's rate limit).
  Pulses near_current(double step_us) {
    const auto s = backend_->status();
    Pulses p{};
    for (std::size_t i = 0; i < p.size(); ++i) {
      const double c = s.current_us[i];
      p[i] = c + step_us <= kFirmwareMaxUs - 50 ? c + step_us : c - step_us;
    }
    return p;
  }

  void arm_ok() {
    const auto r = backend_->arm();
    ASSERT_TRUE(r.ok) << r.message;
    ASSERT_TRUE(eventually([&] { return backend_->status().device == DeviceStatus::armed; }, within(1s)))
        << describe(backend_->status());
  }

  // Nothing moves for `d`: current and commanded pulses stay where they are.
  void expect_still_for(std::chrono::milliseconds d) {
    const auto before = backend_->status();
    std::this_thread::sleep_for(d);
    const auto after = backend_->status();
    for (std::size_t i = 0; i < kBackendChannels; ++i) {
      EXPECT_EQ(after.current_us[i], before.current_us[i]) << "channel " << i << ": " << describe(after);
      EXPECT_EQ(after.commanded_us[i], before.commanded_us[i]) << "channel " << i << ": " << describe(after);
    }
  }

  std::shared_ptr<void> keep_;
  std::unique_ptr<RobotBackend> backend_;
  BackendCapabilities caps_;
  bool needs_hooks_ = false;
};

// The cases that inject faults through BackendTestHooks (dropped link, stalled host).
class BackendFaultContract : public BackendContract {
 protected:
  BackendFaultContract() { needs_hooks_ = true; }
};

#ifdef TELEARM_CONTRACT_SIM  // backend-independent: once, in the unit binary
TEST(BackendSpec, MakeBackendRejectsBadSpecsNamingTheAcceptedForms) {
  for (const std::string spec : {"", "simulator", "serial:", "legacy", "tcp:1.2.3.4", "SIM"}) {
    try {
      (void)make_backend(spec, {});
      ADD_FAILURE() << "accepted '" << spec << "'";
    } catch (const BackendError& e) {
      const std::string m = e.what();
      for (const char* form : {"sim", "avrsim", "serial:DEV", "legacy:DEV"}) EXPECT_NE(m.find(form), std::string::npos) << m;
      std::string quoted = "'";
      quoted += spec;
      quoted += "'";
      EXPECT_NE(m.find(quoted), std::string::npos) << m;
    }
  }
  // The accepted forms construct without connecting (nothing is opened yet).
  EXPECT_NE(make_backend("sim", {}), nullptr);
  EXPECT_NE(make_backend("serial:/dev/telearm-no-such-port", {}), nullptr);
  auto serial = make_backend("serial:/dev/telearm-no-such-port", {});
  try {
    serial->connect(500ms);
    ADD_FAILURE() << "connected to a missing port";
  } catch (const BackendError& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/telearm-no-such-port"), std::string::npos) << e.what();
  }
  EXPECT_EQ(serial->status().device, DeviceStatus::disconnected);
  EXPECT_FALSE(serial->last_error().empty());
}

TEST(BackendSpec, DeviceStatusNames) {
  EXPECT_STREQ(to_string(DeviceStatus::disconnected), "disconnected");
  EXPECT_STREQ(to_string(DeviceStatus::link_lost), "link_lost");
  EXPECT_STREQ(to_string(DeviceStatus::estop), "estop");
}
#endif

TEST_P(BackendContract, AfterConnectTheDeviceIsDisarmedAndNothingMoves) {
  const auto s = backend_->status();
  EXPECT_EQ(s.device, DeviceStatus::disarmed) << describe(s);
  EXPECT_GE(s.generation, 1u);
  EXPECT_FALSE(backend_->describe().empty());
  if (caps_.telemetry) {
    EXPECT_FALSE(s.outputs_on) << "the firmware boots with its outputs off";
    EXPECT_FALSE(backend_->firmware().empty());
  }
  expect_still_for(300ms);
}

TEST_P(BackendContract, PulsesWhileDisarmedMoveNothingAndAreCountedSkipped) {
  const auto before = backend_->status();
  const Pulses target = near_current(150);
  for (int i = 0; i < 10; ++i) backend_->send_pulses(target);
  expect_still_for(300ms);
  const auto after = backend_->status();
  EXPECT_EQ(after.device, DeviceStatus::disarmed);
  EXPECT_EQ(after.targets_sent, before.targets_sent);
  EXPECT_GE(after.targets_skipped, before.targets_skipped + 10);
}

TEST_P(BackendContract, ArmedPulsesArriveUnderTheDeviceRateLimit) {
  arm_ok();
  EXPECT_TRUE(backend_->status().outputs_on || !caps_.telemetry);
  const double step_us = 200;
  const Pulses target = near_current(step_us);
  const auto t0 = Clock::now();
  backend_->send_pulses(target);
  ASSERT_TRUE(reaches(target, within(3s))) << describe(backend_->status()) << "; " << backend_->last_error();
  const double took_s = std::chrono::duration<double>(Clock::now() - t0).count();
  if (caps_.telemetry) {
    // The device moves at most max_speed: 200 µs take >= 0.2 s (some slack for timer granularity).
    EXPECT_GE(took_s, 0.8 * step_us / kMaxSpeedUsPerS);
    const auto s = backend_->status();
    for (std::size_t i = 0; i < kBackendChannels; ++i) EXPECT_EQ(s.commanded_us[i], target[i]);
    EXPECT_EQ(s.last_clamp_mask, 0);
  }
  EXPECT_GE(backend_->status().targets_sent, 1u);
}

TEST_P(BackendContract, TargetsOutsideTheDeviceLimitsAreClampedAndReported) {
  arm_ok();
  Pulses target = near_current(50);
  target[0] = 3000;  // above max_us
  target[1] = 100;   // below min_us
  backend_->send_pulses(target);
  ASSERT_TRUE(eventually([&] { return backend_->status().last_clamp_mask == 0b11; }, within(3s)))
      << int{backend_->status().last_clamp_mask};
  ASSERT_TRUE(eventually([&] {
    const auto s = backend_->status();
    return std::abs(s.commanded_us[0] - kFirmwareMaxUs) <= tolerance_us() &&
           std::abs(s.commanded_us[1] - kFirmwareMinUs) <= tolerance_us();
  }, within(2s))) << describe(backend_->status());
}

TEST_P(BackendContract, LatestValueSkipsIntermediateTargetsAndEndsAtTheLast) {
  arm_ok();
  Pulses base = near_current(0);
  // Inside the limits with room for the jitter (legacy starts at 0° = 544 µs).
  for (double& b : base) b = std::clamp(b, kFirmwareMinUs + 150, kFirmwareMaxUs - 150);
  std::mt19937 rng(20261213);  // seeded: the same targets every run
  std::uniform_real_distribution<double> jitter(-80, 80);
  const auto before = backend_->status();
  Pulses target = base;
  constexpr int kTargets = 1000;
  for (int k = 0; k < kTargets; ++k) {
    for (std::size_t i = 0; i < target.size(); ++i) target[i] = std::round(base[i] + jitter(rng));
    backend_->send_pulses(target);  // as fast as the control thread can: far faster than any link
  }
  ASSERT_TRUE(reaches(target, within(4s))) << describe(backend_->status());
  const auto s = backend_->status();
  const auto sent = s.targets_sent - before.targets_sent;
  const auto skipped = s.targets_skipped - before.targets_skipped;
  EXPECT_GE(sent, 1u);
  EXPECT_LT(sent, kTargets / 4) << "latest-value: a fast producer must not queue frames";
  // Every target is accounted for (a legacy packet that went unconfirmed is retried: >=).
  EXPECT_GE(sent + skipped + (s.targets_refused - before.targets_refused), static_cast<std::uint64_t>(kTargets));
}

TEST_P(BackendContract, EstopLatchesUntilResetAndResetNeverArms) {
  arm_ok();
  backend_->send_pulses(near_current(300));
  std::this_thread::sleep_for(100ms);  // mid-move
  const auto r = backend_->estop();
  ASSERT_TRUE(r.ok) << r.message;
  ASSERT_TRUE(eventually([&] { return backend_->status().device == DeviceStatus::estop; }, within(1s)))
      << describe(backend_->status());
  if (caps_.estop) {
    EXPECT_TRUE(eventually([&] { return !backend_->status().outputs_on; }, within(1s)));
    // Held where the e-stop found it: reported by the device.
    std::this_thread::sleep_for(100ms);
  } else {
    // Host-side stop only: a legacy sweep in progress runs to its end.
    std::this_thread::sleep_for(3s);
  }
  const auto sent = backend_->status().targets_sent;
  for (int i = 0; i < 20; ++i) backend_->send_pulses(near_current(120));
  expect_still_for(300ms);
  EXPECT_EQ(backend_->status().targets_sent, sent) << "targets after an e-stop must not go out";
  const auto refused = backend_->arm();
  EXPECT_FALSE(refused.ok);
  EXPECT_FALSE(refused.message.empty());
  EXPECT_EQ(backend_->status().device, DeviceStatus::estop);

  const auto reset = backend_->reset();
  ASSERT_TRUE(reset.ok) << reset.message;
  ASSERT_TRUE(eventually([&] { return backend_->status().device == DeviceStatus::disarmed; }, within(1s)))
      << describe(backend_->status());
  backend_->send_pulses(near_current(120));
  expect_still_for(300ms);
  EXPECT_EQ(backend_->status().device, DeviceStatus::disarmed) << "reset must never arm";
  arm_ok();
}

TEST_P(BackendFaultContract, DroppedLinkReconnectsDisarmedAndNothingMovesUntilArm) {
  auto* hooks = backend_->test_hooks();
  arm_ok();
  const Pulses first = near_current(100);
  backend_->send_pulses(first);
  ASSERT_TRUE(reaches(first, within(2s)));
  const auto gen = backend_->status().generation;
  hooks->drop_link();
  ASSERT_TRUE(eventually([&] {
    const auto s = backend_->status();
    return s.generation > gen && s.device == DeviceStatus::disarmed;
  }, within(5s))) << describe(backend_->status());
  const auto sent = backend_->status().targets_sent;
  backend_->send_pulses(near_current(150));
  expect_still_for(300ms);
  EXPECT_EQ(backend_->status().targets_sent, sent);
  EXPECT_EQ(backend_->status().device, DeviceStatus::disarmed) << "never re-armed by itself";
  arm_ok();
  const Pulses second = near_current(150);
  backend_->send_pulses(second);
  EXPECT_TRUE(reaches(second, within(2s))) << describe(backend_->status());
}

TEST_P(BackendFaultContract, DeviceWatchdogHoldsWhenTheHostFallsSilent) {
  auto* hooks = backend_->test_hooks();
  if (!caps_.telemetry) GTEST_SKIP() << "needs a device watchdog (telemetry reports link_lost)";
  arm_ok();
  hooks->stall_link(true);
  const auto t0 = Clock::now();
  ASSERT_TRUE(eventually([&] { return backend_->status().device == DeviceStatus::link_lost; }, within(2s)))
      << describe(backend_->status());
  // 250 ms watchdog: not before it, and reported within a few telemetry periods after.
  EXPECT_GE(Clock::now() - t0, 200ms);
  hooks->stall_link(false);
  const auto sent = backend_->status().targets_sent;
  backend_->send_pulses(near_current(150));
  expect_still_for(300ms);
  EXPECT_EQ(backend_->status().targets_sent, sent);
  EXPECT_NE(backend_->status().device, DeviceStatus::armed) << "a watchdog hold ends only with arm()";
  const auto reset = backend_->reset();
  ASSERT_TRUE(reset.ok) << reset.message;
  EXPECT_TRUE(eventually([&] { return backend_->status().device == DeviceStatus::disarmed; }, within(1s)));
  arm_ok();
}

TEST_P(BackendContract, SendPulsesNeitherAllocatesNorBlocksWhileTheLinkStalls) {
  arm_ok();
  auto* hooks = backend_->test_hooks();
  if (hooks != nullptr) hooks->stall_link(true);
  Pulses target = near_current(0);
  auto worst = Clock::duration::zero();
  const long before = telearm::testing::thread_allocation_count();
  for (int k = 0; k < 5000; ++k) {
    target[0] += (k % 2 == 0) ? 1 : -1;
    const auto t0 = Clock::now();
    backend_->send_pulses(target);
    worst = std::max(worst, Clock::now() - t0);
  }
  const long allocations = telearm::testing::thread_allocation_count() - before;
  if (hooks != nullptr) hooks->stall_link(false);
  EXPECT_EQ(allocations, 0);
  // Generous for a loaded CI machine; a blocking call would take a retransmit timeout (>= 25 ms).
  EXPECT_LT(worst, 10ms) << std::chrono::duration<double, std::micro>(worst).count() << " µs";
  // The counter does see this thread's allocations (the check can fail).
  const long probe = telearm::testing::thread_allocation_count();
  auto* v = new std::vector<int>(100);
  delete v;
  EXPECT_GT(telearm::testing::thread_allocation_count(), probe);
}

std::vector<BackendCase> cases() {
  std::vector<BackendCase> out;
#ifdef TELEARM_CONTRACT_SIM
  out.push_back({"sim", [] { return std::pair{std::shared_ptr<void>{}, make_backend("sim", {})}; }, 2000ms});
#endif
#ifdef TELEARM_CONTRACT_AVRSIM
  out.push_back({"avrsim", [] {
                   ::setenv("TELEARM_AVRSIM", TELEARM_AVRSIM_EXE, 1);
                   ::setenv("TELEARM_FIRMWARE_ELF", TELEARM_FIRMWARE_ELF, 1);
                   return std::pair{std::shared_ptr<void>{}, make_backend("avrsim", {})};
                 }, 10000ms, 3});
  out.push_back({"legacy", [] {
                   link::SimulatedArmOptions so;
                   so.avrsim_exe = TELEARM_AVRSIM_EXE;
                   so.firmware_elf = THESIS_FIRMWARE_ELF;
                   auto arm = std::make_shared<link::SimulatedArm>(so);
                   auto backend = make_backend("legacy:" + arm->pty(), {});
                   return std::pair{std::shared_ptr<void>(arm), std::move(backend)};
                 }, 10000ms, 3});
#endif
#ifdef TELEARM_CONTRACT_BUS
  // Six STS3215 on a telearm-bussim started here, opened as a serial device by path.
  out.push_back({"feetech", [] {
                   link::SimulatorProcessOptions so;
                   so.exe = TELEARM_BUSSIM_EXE;
                   so.args = {"--protocol", "feetech", "--ids", "1,2,3,4,5,6", "--exit-on-stdin-eof"};
                   so.ready_timeout = 5000ms;
                   auto sim = std::make_shared<link::SimulatedArm>(so);
                   auto backend = make_backend("feetech:" + sim->pty(), {});
                   return std::pair{std::shared_ptr<void>(sim), std::move(backend)};
                 }, 5000ms, 2});
  // Six XL430-W250 on the telearm-bussim that the backend starts itself.
  out.push_back({"dynamixel", [] {
                   ::setenv("TELEARM_BUSSIM", TELEARM_BUSSIM_EXE, 1);
                   return std::pair{std::shared_ptr<void>{}, make_backend("bussim:dynamixel", {})};
                 }, 5000ms, 2});
#endif
  return out;
}

std::string case_name(const ::testing::TestParamInfo<BackendCase>& p) { return p.param.name; }
INSTANTIATE_TEST_SUITE_P(Backends, BackendContract, ::testing::ValuesIn(cases()), case_name);
INSTANTIATE_TEST_SUITE_P(Backends, BackendFaultContract, ::testing::ValuesIn(cases()), case_name);

}  // namespace
}  // namespace telearm::station
