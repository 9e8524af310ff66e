// session_test.cpp — Session against the real firmware core over a socketpair (label unit):
// handshake, version mismatch, arm / SET_TARGETS / ACK, NACK when not armed, retransmission of a
// dropped frame, bounded failure, heartbeat keeping the watchdog fed, e-stop latch, config, and
// reconnection that never re-arms.
#include <gtest/gtest.h>

#include <atomic>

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

}  // namespace
}  // namespace telearm::testing
