// link_backend_avrsim_loss_test.cpp — an `avrsim` backend whose simulator dies (label
// integration, the real firmware ELF in simavr): kill -9 of the child is seen as a lost link at
// once (not after the 2 s silence timeout), and the dead child's pty path is never opened again,
// also when another simulator has been given the same /dev/pts number.
#include <gtest/gtest.h>
#include <signal.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include "link_test_support.hpp"
#include "telearm/link/serial_transport.hpp"
#include "telearm/link/simulated_arm.hpp"
#include "telearm/station/robot_backend.hpp"
#include "telearm/station/session_backend.hpp"

namespace telearm::test {
namespace {

using station::DeviceStatus;
using Clock = std::chrono::steady_clock;

template <class Pred>
bool eventually(Pred pred, std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (!pred()) {
    if (Clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return true;
}

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

std::vector<std::string> fw_args(int report_hz) {
  return {"--elf", TELEARM_FIRMWARE_ELF, "--speed", "1", "--report-hz", std::to_string(report_hz)};
}

// "avrsim /dev/pts/7 (/path/telearm_fw.elf)" -> "/dev/pts/7".
std::string pty_of(const std::string& description) {
  const std::string prefix = "avrsim ";
  const auto end = description.find(" (");
  if (description.rfind(prefix, 0) != 0 || end == std::string::npos) return {};
  return description.substr(prefix.size(), end - prefix.size());
}

std::unique_ptr<station::RobotBackend> avrsim_backend() {
  ::setenv("TELEARM_AVRSIM", TELEARM_AVRSIM_EXE, 1);
  ::setenv("TELEARM_FIRMWARE_ELF", TELEARM_FIRMWARE_ELF, 1);
  return station::make_avrsim_backend({});
}

TEST(LinkBackendAvrsim, KilledSimulatorIsSeenAtOnceAndItsPtyIsNeverReopened) {
  auto backend = avrsim_backend();
  backend->connect(15s);
  auto* sb = dynamic_cast<station::SessionBackend*>(backend.get());
  ASSERT_NE(sb, nullptr);
  const int pid = sb->device_pid();
  ASSERT_GT(pid, 0) << "the avrsim backend must know its simulator's pid";
  const std::string pty = pty_of(backend->describe());
  ASSERT_FALSE(pty.empty()) << backend->describe();
  const auto arm = backend->arm();
  ASSERT_TRUE(arm.ok) << arm.message;
  ASSERT_TRUE(eventually([&] { return backend->status().device == DeviceStatus::armed; }, 2s));
  const auto gen = backend->status().generation;

  // The control thread keeps streaming targets, as the Station does while MOVING: the backend's
  // sender is then busy with the link when it goes.
  std::atomic<bool> stop{false};
  std::thread control([&] {
    std::array<double, station::kBackendChannels> p{1500, 1500, 1500, 1500, 1500, 1500};
    for (int k = 0; !stop; ++k) {
      p[0] = 1450 + k % 100;
      backend->send_pulses(p);
      std::this_thread::sleep_for(10ms);
    }
  });
  ASSERT_TRUE(eventually([&] { return backend->status().targets_sent >= 5; }, 3s));

  const auto t0 = Clock::now();
  ASSERT_EQ(::kill(pid, SIGKILL), 0);
  const bool noticed = eventually([&] { return backend->status().device != DeviceStatus::armed; }, 5s);
  const double noticed_ms = ms_since(t0);
  std::printf("kill -9 of telearm-avrsim (pid %d): backend not armed after %.1f ms (silence timeout 2000 ms)\n", pid,
              noticed_ms);
  ASSERT_TRUE(noticed);
  EXPECT_LT(noticed_ms, 200.0);
  EXPECT_EQ(backend->status().device, DeviceStatus::disconnected);
  EXPECT_FALSE(backend->status().outputs_on);

  // The reason names the dead child and what to do, once the session tried to reopen.
  ASSERT_TRUE(eventually([&] { return backend->last_error().find("exited (signal 9)") != std::string::npos; }, 3s))
      << backend->last_error();
  EXPECT_NE(backend->last_error().find("restart the station"), std::string::npos) << backend->last_error();

  // Another simulator starts; the kernel hands out the lowest free pty number, so it usually
  // gets the dead one's. Over several reconnect attempts (backoff <= 1 s) the backend must not
  // connect to it, and that simulator must never be armed (its measured outputs stay off).
  AvrsimProcess other(TELEARM_AVRSIM_EXE, fw_args(50));
  const std::string other_pty = start_sim(other);
  std::printf("second simulator got %s (the dead one had %s)%s\n", other_pty.c_str(), pty.c_str(),
              other_pty == pty ? ": same path" : "");
  std::vector<PulseSample> samples;
  collect_until(other, samples, [](const PulseSample& p) { return p.t_s > 2.5; }, 10s);
  ASSERT_FALSE(samples.empty());
  for (const auto& p : samples)
    for (const auto& v : p.us) EXPECT_FALSE(v.has_value()) << "the second simulator emits pulses at t=" << p.t_s;
  const auto s = backend->status();
  EXPECT_EQ(s.device, DeviceStatus::disconnected);
  EXPECT_EQ(s.generation, gen) << "the backend connected again after its simulator died";
  EXPECT_NE(backend->last_error().find("exited (signal 9)"), std::string::npos) << backend->last_error();

  // Commands fail with the reason, bounded.
  const auto t1 = Clock::now();
  const auto estop = backend->estop();
  EXPECT_FALSE(estop.ok);
  EXPECT_LT(ms_since(t1), 3000.0);
  const auto rearm = backend->arm();
  EXPECT_FALSE(rearm.ok);
  stop = true;
  control.join();
}

TEST(LinkBackendAvrsim, TheFactoryRefusesADeadChildsPtyEvenWhenAnotherSimulatorHasIt) {
  link::SimulatedArmOptions so;
  so.avrsim_exe = TELEARM_AVRSIM_EXE;
  so.firmware_elf = TELEARM_FIRMWARE_ELF;
  auto arm = std::make_shared<link::SimulatedArm>(so);
  const std::string pty = arm->pty();
  const auto open = link::simulated_arm_factory(arm, 115200);
  EXPECT_FALSE(arm->exited().has_value());
  open()->close();  // opens while the child lives

  ASSERT_EQ(::kill(arm->pid(), SIGKILL), 0);
  ASSERT_TRUE(eventually([&] { return arm->exited().has_value(); }, 5s));
  EXPECT_NE(arm->exited()->find("exited (signal 9)"), std::string::npos) << *arm->exited();
  // Several simulators in turn: until one gets the dead child's pty number (or we give up).
  std::vector<std::unique_ptr<AvrsimProcess>> others;
  std::string other_pty;
  for (int i = 0; i < 3 && other_pty != pty; ++i) {
    others.push_back(std::make_unique<AvrsimProcess>(TELEARM_AVRSIM_EXE, fw_args(0)));
    other_pty = start_sim(*others.back());
  }
  std::printf("dead child's pty %s; another simulator now has %s\n", pty.c_str(), other_pty.c_str());
  try {
    open();
    FAIL() << "the factory opened " << pty << " after its simulator died";
  } catch (const link::TransportError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("exited (signal 9)"), std::string::npos) << msg;
    EXPECT_NE(msg.find(pty), std::string::npos) << msg;
    EXPECT_NE(msg.find("restart the station"), std::string::npos) << msg;
  }
  if (other_pty == pty) {
    // The hazard is real: by path alone the same name opens the other simulator's pty.
    EXPECT_NO_THROW(link::serial_factory(pty, 115200)()->close());
  } else {
    std::printf("(no simulator got the same number here; the refusal above did not depend on it)\n");
  }
}

}  // namespace
}  // namespace telearm::test
