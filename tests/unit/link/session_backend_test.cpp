// session_backend_test.cpp — station::SessionBackend over a Session to the real firmware core on
// a socketpair (label unit): estop() from one thread goes on the wire at once while another
// thread is inside reset() waiting for a device that does not answer, and it voids that RESET
// (which is not retransmitted after it); a hang-up shows as disconnected in status() at once.
#include <gtest/gtest.h>

#include <cstdio>
#include <future>
#include <thread>

#include "session_device_rig.hpp"
#include "telearm/station/session_backend.hpp"

namespace telearm::testing {
namespace {

using station::DeviceStatus;
using station::SessionBackend;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

template <class Pred>
bool eventually(Pred pred, std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (!pred()) {
    if (Clock::now() >= deadline) return false;
    std::this_thread::sleep_for(1ms);
  }
  return true;
}

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

// Patient with a mute device (nothing gives up on its own during a test), so only the code under
// test can end a wait early.
link::SessionOptions patient() {
  link::SessionOptions opt;
  opt.silence_timeout = 10s;
  opt.command_timeout = 3s;
  opt.max_tries = 1000;
  return opt;
}

std::unique_ptr<SessionBackend> backend_on(FirmwareOnSocket& dev, WireLog& wire) {
  return std::make_unique<SessionBackend>("rig", [&dev, &wire](std::chrono::milliseconds) {
    station::SessionDevice d;
    d.open = [&wire, inner = dev.factory()]() -> std::unique_ptr<link::Transport> {
      return std::make_unique<RecordingTransport>(inner(), wire);
    };
    d.description = "firmware core on a socketpair";
    return d;
  }, patient());
}

TEST(SessionBackend, EstopGoesOutAtOnceWhileAnotherThreadWaitsInResetAndVoidsThatReset) {
  FirmwareOnSocket dev;
  WireLog wire;
  auto backend = backend_on(dev, wire);
  backend->connect(2s);
  ASSERT_TRUE(backend->arm().ok);
  ASSERT_TRUE(backend->estop().ok);
  ASSERT_EQ(dev.state(), proto::DeviceState::kEstop);

  dev.mute_ = true;  // a device that stopped answering (its input still buffers, in order)
  auto reset = std::async(std::launch::async, [&] { return backend->reset(); });
  ASSERT_TRUE(eventually([&] { return wire.count(proto::MsgType::kReset) >= 2; }, 2s)) << "RESET not retransmitting";
  ASSERT_EQ(reset.wait_for(0ms), std::future_status::timeout) << "reset() should still wait for the device";

  const int estops_before = wire.count(proto::MsgType::kEstop);
  const auto t0 = Clock::now();
  auto estop = std::async(std::launch::async, [&] { return backend->estop(); });
  ASSERT_TRUE(eventually([&] { return wire.count(proto::MsgType::kEstop) > estops_before; }, 3s));
  const double on_wire_ms = ms_since(t0);
  std::printf("ESTOP on the wire %.2f ms after estop() while reset() waited\n", on_wire_ms);
  EXPECT_LT(on_wire_ms, 50.0);
  // The waiting reset() ends now, refused, instead of retransmitting behind the ESTOP.
  ASSERT_EQ(reset.wait_for(200ms), std::future_status::ready);
  const auto r = reset.get();
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.message.find("superseded by ESTOP"), std::string::npos) << r.message;
  const int resets = wire.count(proto::MsgType::kReset);
  ASSERT_TRUE(eventually([&] { return wire.count(proto::MsgType::kEstop) >= estops_before + 3; }, 3s));
  EXPECT_EQ(wire.count(proto::MsgType::kReset), resets) << "RESET retransmitted after the ESTOP";

  dev.mute_ = false;
  ASSERT_EQ(estop.wait_for(4s), std::future_status::ready);
  const auto e = estop.get();
  EXPECT_TRUE(e.ok) << e.message;
  ASSERT_TRUE(eventually([&] { return backend->status().device == DeviceStatus::estop; }, 2s));
  EXPECT_EQ(dev.state(), proto::DeviceState::kEstop) << "a RESET reached the device after the ESTOP";
}

TEST(SessionBackend, AHangUpShowsDisconnectedAtOnceWhileTargetsStream) {
  FirmwareOnSocket dev;
  WireLog wire;
  auto backend = backend_on(dev, wire);
  backend->connect(2s);
  ASSERT_TRUE(backend->arm().ok);
  ASSERT_TRUE(eventually([&] { return backend->status().device == DeviceStatus::armed; }, 1s));
  std::atomic<bool> stop{false};
  std::thread control([&] {
    std::array<double, station::kBackendChannels> p{1500, 1500, 1500, 1500, 1500, 1500};
    for (int k = 0; !stop; ++k) {
      p[0] = 1450 + k % 100;
      backend->send_pulses(p);
      std::this_thread::sleep_for(5ms);  // the sender idles between targets (RTT ~1 ms)
    }
  });
  ASSERT_TRUE(eventually([&] { return backend->status().targets_sent >= 5; }, 2s));
  const auto t0 = Clock::now();
  dev.hang_up();
  ASSERT_TRUE(eventually([&] { return backend->status().device != DeviceStatus::armed; }, 5s));
  const double ms = ms_since(t0);
  std::printf("backend not armed %.2f ms after the hang-up (silence timeout 10000 ms)\n", ms);
  EXPECT_LT(ms, 50.0);
  EXPECT_EQ(backend->status().device, DeviceStatus::disconnected);
  EXPECT_FALSE(backend->status().outputs_on);
  stop = true;
  control.join();
}

}  // namespace
}  // namespace telearm::testing
