// The firmware core's behaviour on the host HAL, against expectations derived from
// docs/protocol.md §5 (not from the code): boot without motion, clamping, exact rate limiting
// over simulated time, the link watchdog, the e-stop latch, the configuration in EEPROM, the
// legacy 0xFE probe, and the telemetry counters.
#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <vector>

#include "firmware/core/config_store.hpp"
#include "unit/firmware/firmware_rig.hpp"

namespace proto = telearm::protocol;
using telearm::testing::FirmwareRig;
using telearm::testing::frame_bytes;
using State = proto::DeviceState;

namespace {

proto::DeviceConfig narrow_config() {
  proto::DeviceConfig c = telearm::fw::default_config();
  c.servo[0].min_us = 1000;
  c.servo[0].max_us = 2000;
  c.servo[1].max_speed_us_per_s = 250;
  c.watchdog_ms = 300;
  c.telemetry_period_ms = 100;
  return c;
}

void expect_all_emitted(const FirmwareRig& rig, uint16_t us) {
  for (uint8_t i = 0; i < proto::kServoCount; ++i) EXPECT_EQ(rig.hal.emitted_us(i), us) << "servo " << int(i);
}

}  // namespace

// ---- boot ---------------------------------------------------------------------------------------

TEST(Controller, BootsDisarmedWithOutputsOffAndNeverMoves) {
  FirmwareRig rig;
  EXPECT_EQ(rig.fw().state(), State::kDisarmed);
  EXPECT_FALSE(rig.hal.outputs_on);
  const uint32_t writes = rig.hal.servo_writes;
  for (int ms = 0; ms < 3000; ++ms) {
    rig.run_ms(1);
    ASSERT_FALSE(rig.hal.outputs_on) << "pulses at " << ms << " ms after boot";
  }
  EXPECT_EQ(rig.hal.servo_writes, writes);  // no sweep hidden behind disabled outputs either
  for (uint8_t i = 0; i < 6; ++i) {
    EXPECT_EQ(rig.fw().current_us(i), 1500);  // stored home, not 0 (the thesis firmware's sweep)
    EXPECT_EQ(rig.hal.pulse_us(i), 1500);
  }
}

TEST(Controller, BootHoldsHomeWhenConfiguredAndStillDoesNotMove) {
  FirmwareRig rig;
  proto::ConfigSet cs;
  cs.config = telearm::fw::default_config();
  cs.config.flags = proto::kConfigFlagHoldHomeAtBoot;
  for (uint8_t i = 0; i < 6; ++i) cs.config.servo[i].home_us = static_cast<uint16_t>(1100 + 100 * i);
  rig.expect_ack(cs);
  rig.reboot();
  EXPECT_TRUE(rig.hal.outputs_on);
  for (int ms = 0; ms < 2000; ms += 10) {
    rig.run_ms(10);
    for (uint8_t i = 0; i < 6; ++i) ASSERT_EQ(rig.hal.emitted_us(i), 1100 + 100 * i);
  }
  EXPECT_EQ(rig.fw().state(), State::kDisarmed);
}

// ---- arming and targets -------------------------------------------------------------------------

TEST(Controller, SetTargetsRefusedWhileNotArmed) {
  FirmwareRig rig;
  const proto::Nack n = rig.expect_nack(FirmwareRig::targets({2000, 2000}), proto::NackReason::kState);
  EXPECT_EQ(n.detail, static_cast<uint8_t>(State::kDisarmed));
  EXPECT_EQ(n.acked_type, static_cast<uint8_t>(proto::MsgType::kSetTargets));
  rig.run_ms(1000);
  EXPECT_EQ(rig.fw().target_us(0), 1500);
  EXPECT_EQ(rig.fw().current_us(0), 1500);
  EXPECT_FALSE(rig.hal.outputs_on);
}

TEST(Controller, ArmingEnablesOutputsWithoutMoving) {
  FirmwareRig rig;
  rig.arm();
  EXPECT_EQ(rig.fw().state(), State::kArmed);
  EXPECT_TRUE(rig.hal.outputs_on);
  rig.run_ms_with_heartbeats(500);
  expect_all_emitted(rig, 1500);
}

TEST(Controller, ArmWithAnotherProtocolVersionIsRefused) {
  FirmwareRig rig;
  proto::Arm a;
  a.protocol_version = proto::kProtocolVersion + 1;
  const proto::Nack n = rig.expect_nack(a, proto::NackReason::kVersion);
  EXPECT_EQ(n.detail, proto::kProtocolVersion);
  EXPECT_EQ(rig.fw().state(), State::kDisarmed);
  EXPECT_FALSE(rig.hal.outputs_on);
}

TEST(Controller, MotionIsRateLimitedExactlyOverSimulatedTime) {
  FirmwareRig rig;
  rig.arm();
  // Default 1000 µs/s: after t ms servo 0 has moved exactly t µs. Servo 2 asks for 333 µs/s
  // (lower than the maximum, so honoured): floor(333 t / 1000). Servo 4 asks for more than the
  // maximum and gets the maximum.
  proto::SetTargets m = FirmwareRig::targets({2000, 1500, 1000, 1500, 2300, 1500});
  m.has_speed = true;
  m.speed_us_per_s[2] = 333;
  m.speed_us_per_s[4] = 30000;
  EXPECT_EQ(rig.expect_ack(m), 0);  // nothing clamped
  for (uint32_t t = 1; t <= 1600; ++t) {
    if (t % 100 == 0) rig.send(proto::Heartbeat{});
    rig.run_ms(1);
    ASSERT_EQ(rig.hal.emitted_us(0), std::min<uint32_t>(1500 + t, 2000)) << "t " << t;
    ASSERT_EQ(rig.hal.emitted_us(2), std::max<int32_t>(1500 - int32_t(333 * t / 1000), 1000)) << "t " << t;
    ASSERT_EQ(rig.hal.emitted_us(4), std::min<uint32_t>(1500 + t, 2300)) << "t " << t;
    ASSERT_EQ(rig.hal.emitted_us(1), 1500);
  }
}

TEST(Controller, TargetsAreClampedToConfiguredLimitsAndReported) {
  FirmwareRig rig;
  proto::ConfigSet cs;
  cs.config = narrow_config();
  rig.expect_ack(cs);
  rig.arm();
  const uint8_t clamped = rig.expect_ack(FirmwareRig::targets({2600, 1200, 400}));
  EXPECT_EQ(clamped, 0b101);  // servo 0 above 2000, servo 2 below the default 544
  EXPECT_EQ(rig.fw().target_us(0), 2000);
  EXPECT_EQ(rig.fw().target_us(1), 1200);
  EXPECT_EQ(rig.fw().target_us(2), 544);
  uint16_t max_seen = 0;
  for (int t = 0; t < 2000; ++t) {
    rig.run_ms_with_heartbeats(1);
    max_seen = std::max(max_seen, rig.hal.emitted_us(0));
    ASSERT_GE(rig.hal.emitted_us(2), 544);
  }
  EXPECT_EQ(max_seen, 2000);
  EXPECT_EQ(rig.hal.emitted_us(2), 544);
  // Servo 1's configured 250 µs/s: 300 µs takes 1.2 s, so it has arrived after 2 s.
  EXPECT_EQ(rig.hal.emitted_us(1), 1200);
}

// ---- watchdog -----------------------------------------------------------------------------------

TEST(Controller, LinkLossHoldsPulsesAndNeverReArmsByItself) {
  FirmwareRig rig;
  rig.arm();
  rig.expect_ack(FirmwareRig::targets({2400}));  // at t0
  rig.replies();
  // Silence. 250 ms after the last frame the link is still considered up; one ms later it is lost.
  rig.run_ms(250);
  EXPECT_EQ(rig.fw().state(), State::kArmed);
  EXPECT_EQ(rig.hal.emitted_us(0), 1750);
  rig.run_ms(1);
  EXPECT_EQ(rig.fw().state(), State::kLinkLost);
  EXPECT_EQ(rig.hal.emitted_us(0), 1750);  // held where it was, outputs still on
  EXPECT_TRUE(rig.hal.outputs_on);
  // The state change is reported at once.
  const auto telemetry = rig.replies_of<proto::Telemetry>();
  ASSERT_FALSE(telemetry.empty());
  EXPECT_EQ(telemetry.back().state, State::kLinkLost);
  EXPECT_EQ(telemetry.back().servo[0].current_us, 1750);
  EXPECT_EQ(telemetry.back().servo[0].commanded_us, 1750);
  // The host comes back: heartbeats alone do not re-arm, targets are refused.
  rig.run_ms_with_heartbeats(1000);
  EXPECT_EQ(rig.fw().state(), State::kLinkLost);
  EXPECT_EQ(rig.hal.emitted_us(0), 1750);
  rig.expect_nack(FirmwareRig::targets({2400}), proto::NackReason::kState);
  // Explicit ARM: armed, but the old target is gone; nothing moves until a new SET_TARGETS.
  rig.arm();
  rig.run_ms_with_heartbeats(300);
  EXPECT_EQ(rig.hal.emitted_us(0), 1750);
  rig.expect_ack(FirmwareRig::targets({1800}));
  rig.run_ms_with_heartbeats(100);
  EXPECT_EQ(rig.hal.emitted_us(0), 1800);
}

TEST(Controller, AnyValidFrameFeedsTheWatchdogButGarbageDoesNot) {
  FirmwareRig rig;
  rig.arm();
  std::mt19937 rng(7);
  for (int t = 0; t < 1000; ++t) {
    if (t % 200 == 0) rig.send(proto::ConfigGet{});  // a valid frame, even a read-only one
    rig.run_ms(1);
  }
  EXPECT_EQ(rig.fw().state(), State::kArmed);
  for (int t = 0; t < 400; ++t) {
    std::vector<uint8_t> junk(3);
    for (auto& b : junk) b = static_cast<uint8_t>(rng() & 0x7F);  // never a start byte
    rig.send_raw(junk);
    rig.run_ms(1);
  }
  EXPECT_EQ(rig.fw().state(), State::kLinkLost);
}

// ---- e-stop ------------------------------------------------------------------------------------

TEST(Controller, EstopCutsOutputsLatchesAndResetLeavesItDisarmed) {
  FirmwareRig rig;
  rig.arm();
  rig.expect_ack(FirmwareRig::targets({2000}));
  rig.run_ms_with_heartbeats(100);
  EXPECT_EQ(rig.hal.emitted_us(0), 1600);
  rig.expect_ack(proto::Estop{});
  EXPECT_EQ(rig.fw().state(), State::kEstop);
  EXPECT_FALSE(rig.hal.outputs_on);
  expect_all_emitted(rig, 0);
  // Latched: nothing but RESET gets it out.
  rig.expect_nack(proto::Arm{}, proto::NackReason::kState);
  rig.expect_nack(FirmwareRig::targets({2000}), proto::NackReason::kState);
  rig.expect_nack(proto::Disarm{}, proto::NackReason::kState);
  rig.run_ms_with_heartbeats(1000);
  EXPECT_EQ(rig.fw().state(), State::kEstop);
  expect_all_emitted(rig, 0);
  rig.expect_ack(proto::Reset{});
  EXPECT_EQ(rig.fw().state(), State::kDisarmed);
  EXPECT_FALSE(rig.hal.outputs_on);
  rig.expect_nack(FirmwareRig::targets({2000}), proto::NackReason::kState);
  rig.run_ms_with_heartbeats(500);
  expect_all_emitted(rig, 0);
  // Arming resumes at the pulse held when the e-stop came, with no target left over.
  rig.arm();
  rig.run_ms_with_heartbeats(500);
  EXPECT_EQ(rig.hal.emitted_us(0), 1600);
}

TEST(Controller, DisarmHoldsWhereItIs) {
  FirmwareRig rig;
  rig.arm();
  rig.expect_ack(FirmwareRig::targets({1000}));
  rig.run_ms_with_heartbeats(200);
  rig.expect_ack(proto::Disarm{});
  rig.run_ms_with_heartbeats(500);
  EXPECT_EQ(rig.fw().state(), State::kDisarmed);
  EXPECT_TRUE(rig.hal.outputs_on);
  EXPECT_EQ(rig.hal.emitted_us(0), 1300);
}

// ---- configuration ------------------------------------------------------------------------------

TEST(Controller, ConfigSetPersistsAcrossReboot) {
  FirmwareRig rig;
  proto::ConfigSet cs;
  cs.config = narrow_config();
  rig.expect_ack(cs);
  rig.reboot();
  EXPECT_FALSE(rig.fw().config_from_defaults());
  const uint8_t s = rig.send(proto::ConfigGet{});
  rig.step();
  const auto replies = rig.replies_of<proto::ConfigReply>();
  ASSERT_EQ(replies.size(), 1u);
  EXPECT_EQ(replies[0].req_seq, s);
  EXPECT_EQ(frame_bytes(proto::ConfigSet{replies[0].config}, 0), frame_bytes(cs, 0));
  // And it is in force: the new watchdog (300 ms) and the new limit (2000 on servo 0).
  rig.arm();
  EXPECT_EQ(rig.expect_ack(FirmwareRig::targets({2500})), 1);
  rig.run_ms(300);
  EXPECT_EQ(rig.fw().state(), State::kArmed);
  rig.run_ms(1);
  EXPECT_EQ(rig.fw().state(), State::kLinkLost);
}

TEST(Controller, CorruptEepromFallsBackToDefaultsAndSaysSo) {
  FirmwareRig rig;
  proto::ConfigSet cs;
  cs.config = narrow_config();
  rig.expect_ack(cs);
  rig.hal.eeprom[20] ^= 0x10;  // inside the stored frame
  rig.reboot();
  EXPECT_TRUE(rig.fw().config_from_defaults());
  EXPECT_EQ(rig.fw().config().servo[0].max_us, 2400);
  EXPECT_EQ(rig.fw().config().watchdog_ms, 250);
  rig.run_ms(100);
  const auto t = rig.replies_of<proto::Telemetry>();
  ASSERT_FALSE(t.empty());
  EXPECT_NE(t.back().flags & proto::kTelemetryFlagConfigDefaults, 0);
  EXPECT_EQ(t.back().flags & proto::kTelemetryFlagOutputsOn, 0);
}

TEST(Controller, ConfigSetRefusedWhenArmedInvalidOrUnstorable) {
  FirmwareRig rig;
  proto::ConfigSet cs;
  cs.config = narrow_config();
  rig.arm();
  rig.expect_nack(cs, proto::NackReason::kState);
  rig.expect_ack(proto::Disarm{});
  proto::ConfigSet bad = cs;
  bad.config.servo[4].home_us = 3000;
  EXPECT_EQ(rig.expect_nack(bad, proto::NackReason::kRange).detail, 4);
  rig.hal.eeprom_broken = true;
  rig.expect_nack(cs, proto::NackReason::kStorage);
  EXPECT_EQ(rig.fw().config().servo[0].max_us, 2400);  // not applied
}

TEST(Controller, ConfigSetMayNotMoveAHeldServo) {
  FirmwareRig rig;
  rig.arm();
  rig.expect_ack(FirmwareRig::targets({2300}));
  rig.run_ms_with_heartbeats(1000);
  rig.expect_ack(proto::Disarm{});
  EXPECT_EQ(rig.hal.emitted_us(0), 2300);
  proto::ConfigSet cs;
  cs.config = narrow_config();  // servo 0 max 2000 < held 2300
  EXPECT_EQ(rig.expect_nack(cs, proto::NackReason::kRange).detail, 0);
  EXPECT_EQ(rig.hal.emitted_us(0), 2300);
  // With outputs off (after an e-stop) the same config is accepted and the held value clamped.
  rig.expect_ack(proto::Estop{});
  rig.expect_ack(cs);
  EXPECT_EQ(rig.fw().current_us(0), 2000);
  EXPECT_FALSE(rig.hal.outputs_on);
}

// ---- protocol surface ---------------------------------------------------------------------------

TEST(Controller, LoneLegacyWhoAreYouGetsAnIdentifyReply) {
  FirmwareRig rig;
  rig.send_raw({proto::kLegacyWhoAreYou});
  rig.step();
  const auto ids = rig.replies_of<proto::IdentifyReply>();
  ASSERT_EQ(ids.size(), 1u);
  EXPECT_EQ(ids[0].req_seq, 0);
  EXPECT_EQ(ids[0].protocol_version, proto::kProtocolVersion);
  EXPECT_EQ(ids[0].servo_count, 6);
  EXPECT_EQ(std::string(ids[0].name, strnlen(ids[0].name, 16)), "telearm-fw");
  EXPECT_EQ(ids[0].limits[3].min_us, 544);
  EXPECT_EQ(ids[0].limits[3].max_us, 2400);
}

TEST(Controller, WhoAreYouByteInsideAFrameIsData) {
  FirmwareRig rig;
  rig.arm();
  // 0x04FE = 1278 µs: the low byte on the wire is 0xFE.
  EXPECT_EQ(rig.expect_ack(FirmwareRig::targets({0x04FE})), 0);
  EXPECT_TRUE(rig.replies_of<proto::IdentifyReply>().empty());
  EXPECT_EQ(rig.fw().target_us(0), 0x04FE);
}

TEST(Controller, IdentifyRequestEchoesItsSequenceNumber) {
  FirmwareRig rig;
  const uint8_t s = rig.send(proto::Identify{});
  rig.step();
  const auto ids = rig.replies_of<proto::IdentifyReply>();
  ASSERT_EQ(ids.size(), 1u);
  EXPECT_EQ(ids[0].req_seq, s);
}

TEST(Controller, RefusesUnknownTypesAndWrongLengthsWithReasons) {
  FirmwareRig rig;
  rig.send_raw(frame_bytes(proto::Ack{1, 2, 3}, 9));  // a device->host type sent to the device
  rig.step();
  auto nacks = rig.replies_of<proto::Nack>();
  ASSERT_EQ(nacks.size(), 1u);
  EXPECT_EQ(nacks[0].reason, proto::NackReason::kUnknownType);
  EXPECT_EQ(nacks[0].acked_seq, 9);
  // HEARTBEAT with a payload byte.
  std::vector<uint8_t> out(16);
  telearm::protocol::FrameWriter w(out.data(), out.size(), 10, proto::MsgType::kHeartbeat);
  w.u8(0);
  out.resize(w.finish());
  rig.send_raw(out);
  rig.step();
  nacks = rig.replies_of<proto::Nack>();
  ASSERT_EQ(nacks.size(), 1u);
  EXPECT_EQ(nacks[0].reason, proto::NackReason::kLength);
  EXPECT_EQ(nacks[0].acked_seq, 10);
}

TEST(Controller, CorruptedAndTruncatedCommandsCauseNoMotion) {
  FirmwareRig rig;
  rig.arm();
  rig.run_ms(1);
  const auto good = frame_bytes(FirmwareRig::targets({2400, 600, 2400, 600, 2400, 600}), 77);
  int sent = 0;
  for (size_t byte = 0; byte < good.size(); ++byte) {
    for (int bit = 0; bit < 8; ++bit) {
      auto bad = good;
      bad[byte] = static_cast<uint8_t>(bad[byte] ^ (1u << bit));
      rig.send_raw(bad);
      rig.run_ms(2);
      // A heartbeat completes any candidate the flip left open (it is swallowed and rescanned).
      rig.send(proto::Heartbeat{});
      rig.run_ms(12);
      ++sent;
      for (uint8_t i = 0; i < 6; ++i) ASSERT_EQ(rig.fw().target_us(i), 1500) << byte << ":" << bit;
    }
  }
  for (size_t keep = 1; keep < good.size(); ++keep) {
    rig.send_raw(std::vector<uint8_t>(good.begin(), good.begin() + static_cast<long>(keep)));
    rig.run_ms(20);  // the inter-byte timeout abandons it
    rig.send(proto::Heartbeat{});
    rig.run_ms(1);
    for (uint8_t i = 0; i < 6; ++i) ASSERT_EQ(rig.fw().target_us(i), 1500) << "keep " << keep;
  }
  EXPECT_EQ(rig.fw().state(), State::kArmed);
  expect_all_emitted(rig, 1500);
  EXPECT_GE(rig.fw().telemetry().crc_errors, 100u);
  EXPECT_GE(rig.fw().telemetry().framing_errors, good.size() - 1);
}

TEST(Controller, TelemetryCountsGoodFramesCrcErrorsAndOverruns) {
  FirmwareRig rig;
  for (int i = 0; i < 5; ++i) {
    auto bad = frame_bytes(proto::Heartbeat{}, static_cast<uint8_t>(i));
    bad.back() ^= 0x40;  // CRC high byte
    rig.send_raw(bad);
  }
  rig.send(proto::Heartbeat{});
  rig.send(proto::Heartbeat{});
  rig.hal.pending_overruns = 3;
  rig.hal.pending_framing_errors = 2;
  rig.step();
  const proto::Telemetry t = rig.fw().telemetry();
  EXPECT_EQ(t.crc_errors, 5u);
  EXPECT_EQ(t.good_frames, 2u);
  EXPECT_EQ(t.overruns, 3u);
  EXPECT_EQ(t.framing_errors, 2u);  // UART framing errors; the bad frames were CRC errors
  EXPECT_EQ(t.state, State::kDisarmed);
}

TEST(Controller, TelemetryArrivesAtTheConfiguredPeriodWithUptimeAndLoopTime) {
  FirmwareRig rig;
  rig.hal.us_per_call = 37;  // each micros16() call 37 µs later: a loop takes 37 µs
  rig.replies();
  rig.run_ms(1000);
  auto t = rig.replies_of<proto::Telemetry>();
  EXPECT_EQ(t.size(), 20u);  // default period 50 ms
  ASSERT_FALSE(t.empty());
  EXPECT_EQ(t.back().uptime_ms, 1000u);
  EXPECT_EQ(t.back().rx_age_ms, 1000u);
  EXPECT_EQ(t.back().loop_time_max_us, 37u);
  proto::ConfigSet cs;
  cs.config = telearm::fw::default_config();
  cs.config.telemetry_period_ms = 0;
  rig.expect_ack(cs);
  rig.replies();
  rig.run_ms(1000);
  EXPECT_TRUE(rig.replies_of<proto::Telemetry>().empty());
}

TEST(Controller, FullTransmitBufferDropsWholeFramesOnly) {
  FirmwareRig rig;
  rig.hal.tx_full = true;
  rig.send(proto::Heartbeat{});
  rig.run_ms(100);
  EXPECT_TRUE(rig.hal.tx.empty());
  EXPECT_GT(rig.fw().tx_dropped(), 0u);
  rig.hal.tx_full = false;
  rig.run_ms(50);
  EXPECT_EQ(rig.replies_of<proto::Telemetry>().size(), 1u);
}

TEST(Controller, KicksTheHardwareWatchdogEveryIterationAndReportsAWatchdogReset) {
  FirmwareRig rig;
  const uint32_t before = rig.hal.watchdog_kicks;
  rig.run_ms(100);
  EXPECT_EQ(rig.hal.watchdog_kicks - before, 100u);
  rig.hal.power_cycle();
  rig.hal.watchdog_reset = true;
  rig.boot();
  EXPECT_NE(rig.fw().telemetry().flags & proto::kTelemetryFlagWatchdogReset, 0);
  EXPECT_EQ(rig.fw().state(), State::kDisarmed);
  EXPECT_FALSE(rig.hal.outputs_on);
}
