// session_test.cpp — Session against the real firmware core over a socketpair (label unit):
// handshake, version mismatch, arm / SET_TARGETS / ACK, NACK when not armed, retransmission of a
// dropped frame, bounded failure, heartbeat keeping the watchdog fed, e-stop latch, config,
// reconnection that never re-arms, a hang-up or write error seen at once (a mute device only after
// the silence timeout), and ESTOP never held by the send window nor followed by older requests.
#include <gtest/gtest.h>

#include <algorithm>

#include <atomic>
#include <future>
#include <mutex>
#include <thread>

#include "session_device_rig.hpp"
#include "telearm/link/session.hpp"

namespace telearm::testing {
namespace {

using link::CommandResult;
using link::Session;
using link::SessionOptions;
using namespace std::chrono_literals;

proto::SetTargets targets(std::initializer_list<std::uint16_t> us) {
  proto::SetTargets t;
  t.count = static_cast<std::uint8_t>(us.size());
  std::size_t i = 0;
  for (auto v : us) t.target_us[i++] = v;
  return t;
}

bool is_type(std::span<const std::uint8_t> frame, proto::MsgType type) {
  return frame.size() > 3 && frame[3] == static_cast<std::uint8_t>(type);
}

template <class Pred>
bool eventually(Pred pred, std::chrono::milliseconds timeout) {
  const auto deadline = link::Clock::now() + timeout;
  while (!pred()) {
    if (link::Clock::now() >= deadline) return false;
    std::this_thread::sleep_for(1ms);
  }
  return true;
}

double ms_since(link::Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(link::Clock::now() - t0).count();
}

// A device that stops answering must not end the link during these tests (only the hang-up
// tests end it, and they must do so long before this), nor may a retransmitted request give up.
SessionOptions patient() {
  SessionOptions opt;
  opt.silence_timeout = 10s;
  opt.command_timeout = 5s;
  opt.max_tries = 1000;
  opt.heartbeat_period = 10s;  // no heartbeats: only the test's requests occupy the window
  opt.max_in_flight = 4;
  return opt;
}

TEST(Session, HandshakeIdentifiesTheFirmwareAndLeavesItDisarmed) {
  FirmwareOnSocket dev;
  Session s(dev.factory());
  const auto info = s.wait_connected(2s);
  EXPECT_EQ(info.protocol_version, proto::kProtocolVersion);
  EXPECT_EQ(info.servo_count, 6);
  EXPECT_FALSE(info.name.empty());
  EXPECT_EQ(info.limits[0].min_us, 544);
  EXPECT_EQ(info.limits[0].max_us, 2400);
  EXPECT_EQ(s.generation(), 1u);
  EXPECT_FALSE(s.armed());
  ASSERT_TRUE(s.wait_telemetry([](const proto::Telemetry& t) { return t.state == proto::DeviceState::kDisarmed; }, 1s));
}

TEST(Session, ProtocolVersionMismatchIsRefusedWithBothVersions) {
  FirmwareOnSocket dev([](std::vector<std::uint8_t>& f) {
    if (f[3] == static_cast<std::uint8_t>(proto::MsgType::kIdentifyReply)) {
      f[4 + 1] = 2;  // payload[1] = protocol_version: a future firmware
      refresh_crc(f);
    }
  });
  Session s(dev.factory());
  try {
    s.wait_connected(2s);
    FAIL() << "a v2 device was accepted";
  } catch (const link::LinkError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("v1"), std::string::npos) << msg;
    EXPECT_NE(msg.find("v2"), std::string::npos) << msg;
  }
  EXPECT_EQ(s.state(), link::LinkState::kIncompatible);
  const CommandResult r = s.arm();
  EXPECT_EQ(r.status, CommandResult::Status::kRefused) << r.message;
  EXPECT_NE(r.message.find("mismatch"), std::string::npos) << r.message;
  std::this_thread::sleep_for(50ms);
  EXPECT_EQ(dev.state(), proto::DeviceState::kDisarmed);
}

TEST(Session, ArmThenSetTargetsIsAcknowledgedAndTheDeviceMoves) {
  FirmwareOnSocket dev;
  Session s(dev.factory());
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  EXPECT_TRUE(s.armed());
  const CommandResult r = s.set_targets(targets({1400, 1600, 1500, 1450, 1550, 3000}));
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_EQ(r.ack_detail, 1u << 5) << "servo 5 (3000 us) must be reported clamped";
  EXPECT_EQ(r.tries, 1);
  // 100 us at 1000 us/s: 0.1 s; servo 5 goes 1500 -> 2400: 0.9 s.
  link::TelemetrySnapshot last;
  ASSERT_TRUE(s.wait_telemetry([](const proto::Telemetry& t) {
    return t.servo[0].current_us == 1400 && t.servo[1].current_us == 1600 && t.servo[5].current_us == 2400;
  }, 3s, &last)) << "servo 5 at " << last.telemetry.servo[5].current_us;
  EXPECT_EQ(last.telemetry.servo[5].commanded_us, 2400);
  EXPECT_EQ(dev.with_device([](auto& fw, auto&) { return fw.current_us(1); }), 1600);
  const auto st = s.stats();
  EXPECT_GE(st.acks, 3u);
  EXPECT_GE(st.rtt.samples, 3u);
  EXPECT_GT(st.rtt.p50_ms, 0.0);
  EXPECT_LE(st.rtt.p50_ms, st.rtt.p99_ms);
}

TEST(Session, SetTargetsWhileDisarmedIsNackedWithTheStateAndNothingMoves) {
  FirmwareOnSocket dev;
  Session s(dev.factory());
  s.wait_connected(2s);
  const CommandResult r = s.set_targets(targets({1000, 1000, 1000, 1000, 1000, 1000}));
  EXPECT_EQ(r.status, CommandResult::Status::kNack);
  EXPECT_EQ(r.nack_reason, proto::NackReason::kState);
  EXPECT_EQ(r.nack_detail, static_cast<std::uint8_t>(proto::DeviceState::kDisarmed));
  EXPECT_NE(r.message.find("DISARMED"), std::string::npos) << r.message;
  std::this_thread::sleep_for(100ms);
  EXPECT_EQ(dev.with_device([](auto& fw, auto&) { return fw.target_us(0); }), 1500);
  EXPECT_EQ(dev.with_device([](auto& fw, auto&) { return fw.current_us(0); }), 1500);
}

TEST(Session, ADroppedFrameIsRetransmittedWithTheSameSequenceNumber) {
  FirmwareOnSocket dev;
  std::atomic<int> to_drop{1};
  auto open = [&, inner = dev.factory()]() -> std::unique_ptr<link::Transport> {
    return std::make_unique<DroppingTransport>(inner(), [&](std::span<const std::uint8_t> f) {
      return is_type(f, proto::MsgType::kSetTargets) && to_drop.fetch_sub(1) > 0;
    });
  };
  Session s(open);
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  const CommandResult r = s.set_targets(targets({1300}));
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_EQ(r.tries, 2);
  EXPECT_EQ(s.stats().retransmits, 1u);
  EXPECT_EQ(dev.with_device([](auto& fw, auto&) { return fw.target_us(0); }), 1300);
}

TEST(Session, ARequestThatNeverGetsThroughFailsAfterMaxTriesInBoundedTime) {
  FirmwareOnSocket dev;
  auto open = [inner = dev.factory()]() -> std::unique_ptr<link::Transport> {
    return std::make_unique<DroppingTransport>(inner(), [](std::span<const std::uint8_t> f) {
      return is_type(f, proto::MsgType::kSetTargets);
    });
  };
  SessionOptions opt;
  opt.max_tries = 3;
  Session s(open, opt);
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  const auto t0 = link::Clock::now();
  const CommandResult r = s.set_targets(targets({1300}));
  const auto took = link::Clock::now() - t0;
  EXPECT_EQ(r.status, CommandResult::Status::kTimeout);
  EXPECT_EQ(r.tries, 3);
  EXPECT_NE(r.message.find("3 tries"), std::string::npos) << r.message;
  EXPECT_LT(took, 1500ms);
  EXPECT_EQ(s.stats().timeouts, 1u);
  EXPECT_EQ(dev.with_device([](auto& fw, auto&) { return fw.target_us(0); }), 1500);
}

TEST(Session, HeartbeatsKeepAnIdleArmedDeviceFromItsWatchdog) {
  FirmwareOnSocket dev;
  Session s(dev.factory());
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  std::this_thread::sleep_for(800ms);  // > 3 watchdog periods with no user command
  EXPECT_EQ(dev.state(), proto::DeviceState::kArmed);
  EXPECT_GE(s.stats().heartbeats, 4u);
  EXPECT_TRUE(s.armed());
}

TEST(Session, WithoutHeartbeatsTheDeviceReportsLinkLost) {
  FirmwareOnSocket dev;
  SessionOptions opt;
  opt.heartbeat_period = 10s;  // a host that stops sending
  Session s(dev.factory(), opt);
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  ASSERT_TRUE(s.wait_telemetry([](const proto::Telemetry& t) { return t.state == proto::DeviceState::kLinkLost; }, 1s));
  EXPECT_FALSE(s.armed()) << "the session must notice the device left ARMED";
}

TEST(Session, EstopLatchesUntilReset) {
  FirmwareOnSocket dev;
  Session s(dev.factory());
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  ASSERT_TRUE(s.estop().ok());
  EXPECT_FALSE(s.armed());
  const CommandResult again = s.arm();
  EXPECT_EQ(again.status, CommandResult::Status::kNack);
  EXPECT_EQ(again.nack_detail, static_cast<std::uint8_t>(proto::DeviceState::kEstop));
  ASSERT_TRUE(s.reset().ok());
  EXPECT_EQ(dev.state(), proto::DeviceState::kDisarmed);
  EXPECT_TRUE(s.arm().ok());
}

TEST(Session, ConfigGetReturnsTheDefaultsAndBadConfigIsRefusedLocally) {
  FirmwareOnSocket dev;
  Session s(dev.factory());
  s.wait_connected(2s);
  proto::DeviceConfig c = s.get_config();
  EXPECT_EQ(c.watchdog_ms, 250);
  EXPECT_EQ(c.servo[0].max_speed_us_per_s, 1000);
  c.servo[2].min_us = 2500;  // min > max
  const CommandResult r = s.set_config(c);
  EXPECT_EQ(r.status, CommandResult::Status::kRefused);
  EXPECT_NE(r.message.find("servo 2"), std::string::npos) << r.message;
  c.servo[2].min_us = 600;
  EXPECT_TRUE(s.set_config(c).ok());
  EXPECT_EQ(s.get_config().servo[2].min_us, 600);
}

TEST(Session, ReconnectAfterALostLinkNeverRearms) {
  FirmwareOnSocket dev;
  Session s(dev.factory());
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  ASSERT_TRUE(s.set_targets(targets({1450})).ok());
  ASSERT_EQ(dev.state(), proto::DeviceState::kArmed);
  s.drop_connection("test: unplug");
  const auto deadline = link::Clock::now() + 3s;
  while (s.generation() < 2 && link::Clock::now() < deadline) std::this_thread::sleep_for(10ms);
  ASSERT_EQ(s.generation(), 2u);
  EXPECT_FALSE(s.armed());
  // The session disarmed the device after reconnecting (it was still ARMED: we were gone < 250 ms).
  ASSERT_TRUE(s.wait_telemetry([](const proto::Telemetry& t) { return t.state == proto::DeviceState::kDisarmed; }, 1s));
  EXPECT_EQ(dev.state(), proto::DeviceState::kDisarmed);
  const CommandResult r = s.set_targets(targets({1000}));
  EXPECT_EQ(r.status, CommandResult::Status::kNack) << "a reconnected session must not move without ARM";
  EXPECT_EQ(s.stats().link_losses, 1u);
  EXPECT_EQ(s.stats().connects, 2u);
}

TEST(Session, CommandsWhileTheDeviceIsGoneFailWithinTheTimeout) {
  FirmwareOnSocket dev;
  SessionOptions opt;
  opt.command_timeout = 300ms;
  Session s(dev.factory(), opt);
  s.wait_connected(2s);
  dev.unplugged_ = true;
  s.drop_connection("test: unplug");
  std::this_thread::sleep_for(20ms);
  const auto t0 = link::Clock::now();
  const CommandResult r = s.arm();
  EXPECT_EQ(r.status, CommandResult::Status::kLinkDown) << r.message;
  EXPECT_LT(link::Clock::now() - t0, 1s);
  EXPECT_NE(r.message.find("unplugged"), std::string::npos) << r.message;
  dev.unplugged_ = false;
  EXPECT_NO_THROW(s.wait_connected(3s));
  EXPECT_FALSE(s.armed());
}

TEST(Session, EstopIsWrittenAtOnceWhileTheWindowIsFullOfRequestsADeviceNeverAnswers) {
  FirmwareOnSocket dev;
  WireLog wire;
  auto open = [&, inner = dev.factory()]() -> std::unique_ptr<link::Transport> {
    return std::make_unique<RecordingTransport>(inner(), wire);
  };
  const SessionOptions opt = patient();
  Session s(open, opt);
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  dev.mute_ = true;  // from here on nothing is acknowledged: every request retransmits
  auto arm = s.submit(proto::MsgType::kArm);
  std::vector<std::future<CommandResult>> targets_in_flight;
  for (int i = 0; i < 3; ++i) targets_in_flight.push_back(s.submit_targets(targets({static_cast<std::uint16_t>(1400 + i)})));
  // The window (4) is full: a fifth request waits for a slot instead of going out.
  auto fifth = std::async(std::launch::async, [&] { return s.submit(proto::MsgType::kConfigGet).get(); });
  ASSERT_TRUE(eventually([&] { return wire.count(proto::MsgType::kArm) >= 3; }, 2s)) << "ARM is not being retransmitted";
  EXPECT_EQ(wire.count(proto::MsgType::kConfigGet), 0) << "the window was not full";

  const auto t0 = link::Clock::now();
  auto estop = s.submit(proto::MsgType::kEstop);
  const double submit_ms = ms_since(t0);
  auto frames = wire.snapshot();
  // The I/O thread may write a retransmission or heartbeat right after the ESTOP: look for it.
  const auto estop_at = std::find_if(frames.rbegin(), frames.rend(), [](const auto& f) { return f.type == proto::MsgType::kEstop; });
  ASSERT_TRUE(estop_at != frames.rend()) << "ESTOP not on the wire when submit() returned";
  frames.erase(estop_at.base(), frames.end());  // from here on frames.back() is the ESTOP
  std::printf("ESTOP written %.2f ms after submit with a full window (command_timeout %lld ms)\n", submit_ms,
              static_cast<long long>(opt.command_timeout.count()));
  EXPECT_LT(submit_ms, 100.0);
  const double written_ms = std::chrono::duration<double, std::milli>(frames.back().at - t0).count();
  EXPECT_LT(written_ms, 100.0);
  // Its SEQ is none of the requests it overtook (all of them still unanswered when it went out).
  const std::uint8_t estop_seq = frames.back().seq;
  for (std::size_t i = 0; i + 1 < frames.size(); ++i) {
    if (frames[i].type == proto::MsgType::kArm || frames[i].type == proto::MsgType::kSetTargets) {
      EXPECT_NE(frames[i].seq, estop_seq) << "SEQ reused while in flight";
    }
  }

  // The ARM and the targets it overtook are completed at once as superseded, not left to retransmit.
  ASSERT_EQ(arm.wait_for(100ms), std::future_status::ready);
  const CommandResult a = arm.get();
  EXPECT_EQ(a.status, CommandResult::Status::kRefused) << a.message;
  EXPECT_NE(a.message.find("superseded by ESTOP"), std::string::npos) << a.message;
  for (auto& f : targets_in_flight) {
    ASSERT_EQ(f.wait_for(100ms), std::future_status::ready);
    EXPECT_EQ(f.get().status, CommandResult::Status::kRefused);
  }
  EXPECT_FALSE(s.armed());
  dev.mute_ = false;
  ASSERT_EQ(estop.wait_for(3s), std::future_status::ready);
  EXPECT_TRUE(estop.get().ok());
  EXPECT_EQ(dev.state(), proto::DeviceState::kEstop);
  EXPECT_TRUE(fifth.get().ok()) << "the request that waited for a slot goes out once there is one";
}

TEST(Session, NoArmResetOrTargetIsRetransmittedAfterAnEstop) {
  FirmwareOnSocket dev;
  WireLog wire;
  auto open = [&, inner = dev.factory()]() -> std::unique_ptr<link::Transport> {
    return std::make_unique<RecordingTransport>(inner(), wire);
  };
  Session s(open, patient());
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  ASSERT_TRUE(s.estop().ok());
  ASSERT_EQ(dev.state(), proto::DeviceState::kEstop);
  // A silent device (e.g. a stopped process: its input still buffers) with RESET and ARM
  // retransmitting, then an ESTOP: the device must end latched. Every copy of RESET it
  // receives clears the latch, so one that went out after the ESTOP would leave it DISARMED.
  dev.mute_ = true;
  auto reset = s.submit(proto::MsgType::kReset);
  auto arm = s.submit(proto::MsgType::kArm);
  auto target = s.submit_targets(targets({1300}));
  ASSERT_TRUE(eventually([&] { return wire.count(proto::MsgType::kReset) >= 3; }, 2s));
  auto estop = s.submit(proto::MsgType::kEstop);
  // Several retransmission timeouts of the ESTOP: the older requests (sent earlier, on the same
  // timeout) would have been retransmitted at least twice in this time.
  ASSERT_TRUE(eventually([&] { return wire.count(proto::MsgType::kEstop) >= 2 + 3; }, 3s));
  const auto frames = wire.snapshot();
  // The ESTOP under test is the first one after the RESET went out (the earlier one latched it).
  std::size_t first_reset = frames.size();
  for (std::size_t i = 0; i < frames.size(); ++i)
    if (frames[i].type == proto::MsgType::kReset) {
      first_reset = i;
      break;
    }
  ASSERT_LT(first_reset, frames.size());
  std::size_t estop_at = frames.size();
  for (std::size_t i = first_reset; i < frames.size(); ++i)
    if (frames[i].type == proto::MsgType::kEstop) {
      estop_at = i;
      break;
    }
  ASSERT_LT(estop_at, frames.size());
  int after = 0;
  for (std::size_t i = estop_at + 1; i < frames.size(); ++i) {
    EXPECT_TRUE(frames[i].type == proto::MsgType::kEstop) << "frame type 0x" << std::hex
                                                           << static_cast<unsigned>(frames[i].type) << " after the ESTOP";
    ++after;
  }
  EXPECT_GE(after, 2) << "the ESTOP itself is retransmitted until answered";
  for (auto* f : {&reset, &arm, &target}) {
    ASSERT_EQ(f->wait_for(100ms), std::future_status::ready);
    const CommandResult r = f->get();
    EXPECT_EQ(r.status, CommandResult::Status::kRefused) << r.message;
  }
  dev.mute_ = false;  // the device now reads the whole backlog in order
  ASSERT_EQ(estop.wait_for(3s), std::future_status::ready);
  EXPECT_TRUE(estop.get().ok());
  ASSERT_TRUE(eventually([&] { return s.stats().acks >= 3; }, 2s));
  ASSERT_TRUE(s.wait_telemetry([](const proto::Telemetry&) { return true; }, 1s, nullptr, link::Clock::now()));
  EXPECT_EQ(dev.state(), proto::DeviceState::kEstop) << "a RESET sent before the ESTOP reached the device after it";
}

TEST(Session, AHangUpIsALinkLossAtOnceNotAfterTheSilenceTimeout) {
  FirmwareOnSocket dev;
  Session s(dev.factory(), patient());
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  const auto t0 = link::Clock::now();
  dev.hang_up();
  ASSERT_TRUE(eventually([&] { return s.state() != link::LinkState::kConnected; }, 5s));
  const double lost_ms = ms_since(t0);
  std::printf("hang-up seen after %.2f ms (silence timeout 10000 ms)\n", lost_ms);
  EXPECT_LT(lost_ms, 100.0);
  EXPECT_FALSE(s.armed());
  EXPECT_EQ(s.last_error().find("silent"), std::string::npos) << s.last_error();
  EXPECT_EQ(s.stats().link_losses, 1u);
  // A target for the lost link fails at once, not after command_timeout (5 s here).
  const auto t1 = link::Clock::now();
  const CommandResult r = s.set_targets(targets({1300}));
  EXPECT_EQ(r.status, CommandResult::Status::kLinkDown) << r.message;
  EXPECT_LT(ms_since(t1), 100.0);
}

TEST(Session, AWriteErrorIsALinkLossAtOnce) {
  FirmwareOnSocket dev;
  Session s(dev.factory(), patient());
  s.wait_connected(2s);
  ASSERT_TRUE(s.arm().ok());
  dev.unplugged_ = true;
  dev.stop_reading();  // EPIPE on the next write (and no SIGPIPE killing the process)
  const auto t0 = link::Clock::now();
  const CommandResult r = s.set_targets(targets({1300}));
  EXPECT_EQ(r.status, CommandResult::Status::kLinkDown) << r.message;
  EXPECT_LT(ms_since(t0), 100.0);
  EXPECT_NE(s.state(), link::LinkState::kConnected);
  EXPECT_FALSE(s.armed());
  EXPECT_NE(s.last_error().find("write"), std::string::npos) << s.last_error();
}

TEST(Session, AMuteButPresentDeviceIsLostOnlyAfterTheSilenceTimeout) {
  FirmwareOnSocket dev;
  SessionOptions opt;
  opt.silence_timeout = 400ms;
  Session s(dev.factory(), opt);
  s.wait_connected(2s);
  const auto t0 = link::Clock::now();
  dev.mute_ = true;  // as a SIGSTOPped simulator: the descriptor stays open, nothing answers
  ASSERT_TRUE(eventually([&] { return s.state() != link::LinkState::kConnected; }, 3s));
  const double lost_ms = ms_since(t0);
  EXPECT_GE(lost_ms, 350.0) << "lost before the silence timeout";
  EXPECT_NE(s.last_error().find("silent"), std::string::npos) << s.last_error();
  dev.mute_ = false;
  EXPECT_NO_THROW(s.wait_connected(3s)) << "a device that speaks again is reconnected";
}

}  // namespace
}  // namespace telearm::testing
