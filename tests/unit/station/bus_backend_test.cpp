// bus_backend_test.cpp — the bus-servo backend (bus_backend.hpp): the µs <-> tick map and the
// seam as arithmetic, then the backend against the in-process BusEmulator served on a pty pair
// (real bytes through the kernel's tty layer): connect checks, the seam crossed the short way,
// the EEPROM lock, error bits, a silent servo, dropped and corrupted status packets.
#include <gtest/gtest.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "eventually.hpp"
#include "emulated_bus.hpp"
#include "telearm/bus/emulator.hpp"
#include "telearm/link/serial_transport.hpp"
#include "telearm/station/bus_backend.hpp"

namespace telearm::station {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

using telearm::testing::eventually;

// ---- arithmetic ---------------------------------------------------------------------------------

TEST(TickMap, CalibrationPulsesMapToHalfATurnAroundTheCentre) {
  const TickMap m;  // 544..2400 µs, centre 2048, dir +1, 4096 ticks a turn
  // 1472 µs is servo 90 deg (the middle of 544..2400): the centre tick.
  EXPECT_DOUBLE_EQ(m.ticks_from_us(1472), 2048);
  EXPECT_DOUBLE_EQ(m.ticks_from_us(544), 2048 - 1024);  // servo 0 deg: a quarter turn below
  EXPECT_DOUBLE_EQ(m.ticks_from_us(2400), 2048 + 1024);
  // One servo degree is 4096/360 ticks, whatever the pulse range.
  const double us_per_deg = (2400.0 - 544.0) / 180.0;
  EXPECT_NEAR(m.ticks_from_us(1472 + us_per_deg) - 2048, 4096.0 / 360.0, 1e-9);
  for (double us : {544.0, 700.5, 1472.0, 2012.25, 2400.0}) EXPECT_NEAR(m.us_from_ticks(m.ticks_from_us(us)), us, 1e-9);
}

TEST(TickMap, ReversedServoAndOwnCentre) {
  TickMap m;
  m.center_tick = 1000;
  m.dir = -1;
  m.pulse_min_us = 500;
  m.pulse_max_us = 2500;
  EXPECT_DOUBLE_EQ(m.ticks_from_us(1500), 1000);
  EXPECT_DOUBLE_EQ(m.ticks_from_us(2500), 1000 - 1024);  // more servo angle, fewer ticks
  EXPECT_DOUBLE_EQ(m.us_from_ticks(1000 + 1024), 500);
}

TEST(TickMap, SeamCrossingTravelIsRecognised) {
  TickMap m;
  EXPECT_FALSE(m.travel_crosses_seam());  // 1024..3072
  m.center_tick = 4000;                  // 2976..5024 crosses 4096
  EXPECT_TRUE(m.travel_crosses_seam());
  m.center_tick = 500;  // -524..1524 crosses 0
  EXPECT_TRUE(m.travel_crosses_seam());
  m.center_tick = 1024;  // 0..2048: touches 0, does not cross
  EXPECT_FALSE(m.travel_crosses_seam());
}

TEST(UnwrapTicks, ContinuesAcrossTheSeamTheShortWay) {
  EXPECT_DOUBLE_EQ(unwrap_ticks(10, 4090, 4096), 4106);    // wrapped upwards
  EXPECT_DOUBLE_EQ(unwrap_ticks(4090, 10, 4096), -6);      // wrapped downwards
  EXPECT_DOUBLE_EQ(unwrap_ticks(2000, 2048, 4096), 2000);  // no wrap
  EXPECT_DOUBLE_EQ(unwrap_ticks(100, 4196 + 4096, 4096), 100 + 2 * 4096);  // a whole turn further on
}

// ---- against the emulator ---------------------------------------------------------------------

// The emulator on a pty master in this process (tests/support/emulated_bus.hpp); the backend
// opens the slave like an adapter.
BusPort port_of(const telearm::testing::EmulatedBus& bus) { return {link::serial_factory(bus.pty, 1'000'000), "emulated " + bus.pty, {}}; }
using telearm::testing::EmulatedBus;

bus::EmulatorOptions feetech_chain(std::vector<std::uint8_t> ids = {1, 2, 3}) {
  bus::EmulatorOptions o;
  o.protocol = bus::Protocol::feetech;
  o.model = "sts3215";
  o.ids = std::move(ids);
  o.seed = 7;
  o.time_constant_s = 0.02;
  return o;
}

BusBackendOptions backend_options(bus::Protocol p, std::vector<std::uint8_t> ids = {1, 2, 3}) {
  BusBackendOptions o;
  o.protocol = p;
  o.ids = std::move(ids);
  return o;
}

void arm(RobotBackend& b) {
  const auto r = b.arm();
  ASSERT_TRUE(r.ok) << r.message;
  ASSERT_EQ(b.status().device, DeviceStatus::armed);
}

TEST(BusBackend, ConnectNamesEveryMissingServo) {
  EmulatedBus bus(feetech_chain({1, 2, 4}));
  auto b = make_bus_backend(port_of(bus), backend_options(bus::Protocol::feetech, {1, 2, 3, 4, 5}));
  try {
    b->connect(400ms);
    FAIL() << "connected with servos 3 and 5 missing";
  } catch (const BackendError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("servo id 3 (channel 2) did not answer"), std::string::npos) << m;
    EXPECT_NE(m.find("servo id 5 (channel 4) did not answer"), std::string::npos) << m;
    EXPECT_EQ(m.find("servo id 1 "), std::string::npos) << m;
  }
  EXPECT_EQ(b->status().device, DeviceStatus::disconnected);
  EXPECT_FALSE(b->last_error().empty());
}

TEST(BusBackend, ConnectNamesAWrongModel) {
  bus::EmulatorOptions o;
  o.protocol = bus::Protocol::dynamixel;
  o.model = "xm430-w350";
  o.ids = {1, 2};
  EmulatedBus bus(o);
  BusBackendOptions bo = backend_options(bus::Protocol::dynamixel, {1, 2});
  bo.model = "xl430";
  auto b = make_bus_backend(port_of(bus), bo);
  try {
    b->connect(400ms);
    FAIL() << "connected to XM430s configured as XL430s";
  } catch (const BackendError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("servo id 1 (channel 0) is model 1020 (xm430-w350), expected 1060 (xl430-w250)"), std::string::npos) << m;
    EXPECT_NE(m.find("servo id 2 (channel 1) is model 1020"), std::string::npos) << m;
  }
}

TEST(BusBackend, ConnectSetsTheServosUpWithTorqueOff) {
  EmulatedBus bus(feetech_chain());
  bus.emulator.poke(2, "Torque_Enable", 1);  // left on by an earlier program
  auto b = make_bus_backend(port_of(bus), backend_options(bus::Protocol::feetech));
  b->connect(3s);
  for (std::uint8_t id : {1, 2, 3}) {
    EXPECT_EQ(bus.emulator.get(id, "Torque_Enable"), 0) << int{id};
    EXPECT_EQ(bus.emulator.get(id, "Return_Delay_Time"), 0) << int{id};
    EXPECT_EQ(bus.emulator.get(id, "Goal_Velocity"), std::lround(90.0 * 4096 / 360)) << int{id};  // 90 deg/s
    EXPECT_EQ(bus.emulator.get(id, "Lock"), 1) << "EEPROM locked again after the writes";
  }
  // Unlocked while writing: the EEPROM values survive a power cycle.
  bus.emulator.power_cycle();
  EXPECT_EQ(bus.emulator.get(1, "Return_Delay_Time"), 0);
  const auto s = b->status();
  EXPECT_EQ(s.device, DeviceStatus::disarmed);
  EXPECT_EQ(s.servos[0].id, 1);
  EXPECT_EQ(s.servos[2].id, 3);
  EXPECT_EQ(s.servos[3].id, 0) << "no servo on channel 3";
  EXPECT_NE(b->firmware().find("sts3215 x3"), std::string::npos) << b->firmware();
}

TEST(BusBackend, AJointAcrossTheSeamMovesTheShortWayAndReadsContinuously) {
  EmulatedBus bus(feetech_chain({1}));
  bus.emulator.set_position(1, 4000);  // the joint's centre sits just below the seam
  BusBackendOptions o = backend_options(bus::Protocol::feetech, {1});
  o.center_tick[0] = 4000;
  auto b = make_bus_backend(port_of(bus), o);
  b->connect(3s);
  // The travel (4000 +- 1024) crossed 4096: the backend moved it to the middle of the servo's
  // range with the Homing_Offset (Present = Actual - Offset), kept over a power cycle.
  EXPECT_EQ(bus.emulator.get(1, "Homing_Offset"), 4000 - 2048);
  EXPECT_EQ(bus.emulator.get(1, "Present_Position"), 2048);
  const TickMap m{4000, 1, 4096, 544, 2400};
  ASSERT_TRUE(eventually([&] { return std::abs(b->status().current_us[0] - 1472) < 0.5; }, 2s)) << b->status().current_us[0];
  arm(*b);
  // 30 servo degrees up: raw tick 4000 + 341 = 4341, past the seam.
  const double target_us = m.us_from_servo_deg(120);
  std::array<double, kBackendChannels> p{};
  p.fill(1472);
  p[0] = target_us;
  const auto t0 = Clock::now();
  double last = b->status().current_us[0];
  bool monotonic = true;
  const bool reached = eventually([&] {
    b->send_pulses(p);
    const double now_us = b->status().current_us[0];
    if (now_us < last - 0.5) monotonic = false;
    last = now_us;
    return std::abs(now_us - target_us) <= 1.0;
  }, 3s);
  ASSERT_TRUE(reached) << b->status().current_us[0] << " vs " << target_us;
  // The short way: 341 ticks at 1024 ticks/s, not 3755 the other way round.
  EXPECT_LT(Clock::now() - t0, 2s);
  EXPECT_TRUE(monotonic) << "the reading jumped on the way";
  // Where the emulated servo is, independently: 4341 raw = register 4341 - 1952.
  EXPECT_NEAR(static_cast<double>(bus.emulator.get(1, "Present_Position")), 4341 - 1952, 1);
  bus.emulator.power_cycle();
  EXPECT_EQ(bus.emulator.get(1, "Homing_Offset"), 1952) << "written with the EEPROM unlocked";
}

TEST(BusBackend, ErrorBitsReachTheStatusPerServo) {
  bus::EmulatorOptions eo = feetech_chain();
  eo.error_bits[2] = 0x20 | 0x04;  // overload + overheat on id 2
  EmulatedBus bus(eo);
  auto b = make_bus_backend(port_of(bus), backend_options(bus::Protocol::feetech));
  b->connect(3s);
  ASSERT_TRUE(eventually([&] { return b->status().servo_fault_mask == 0b010; }, 2s)) << int{b->status().servo_fault_mask};
  const auto s = b->status();
  EXPECT_EQ(s.servos[1].fault_bits, servo_fault::overload | servo_fault::overheat);
  EXPECT_EQ(s.servos[0].fault_bits, 0);
  EXPECT_STREQ(servo_fault_name(5), "overload");
  EXPECT_STREQ(servo_fault_name(2), "overheat");
  EXPECT_EQ(s.device, DeviceStatus::disarmed) << "a status flag, not a lost servo";
}

TEST(BusBackend, DroppedAndCorruptedRepliesAreCountedAndTheLoopGoesOn) {
  EmulatedBus bus(feetech_chain());
  auto b = make_bus_backend(port_of(bus), backend_options(bus::Protocol::feetech));
  b->connect(3s);
  arm(*b);
  bus::EmulatorOptions faults = bus.emulator.options();
  faults.drop_probability = 0.1;
  faults.corrupt_probability = 0.1;
  bus.emulator.set_faults(faults);
  const auto before = b->status();
  ASSERT_TRUE(eventually([&] {
    const auto s = b->status();
    return s.link.timeouts > before.link.timeouts + 3 && s.link.host_crc_errors > before.link.host_crc_errors + 3;
  }, 5s)) << b->status().link.timeouts << " timeouts, " << b->status().link.host_crc_errors << " crc";
  const auto s = b->status();
  EXPECT_EQ(s.device, DeviceStatus::armed) << "a bad packet is retried, never ends the loop: " << b->last_error();
  EXPECT_GT(s.link.retransmits, before.link.retransmits);
  // Still driving: a move arrives.
  std::array<double, kBackendChannels> p{};
  for (std::size_t i = 0; i < p.size(); ++i) p[i] = s.current_us[i] + 60;
  EXPECT_TRUE(eventually([&] {
    b->send_pulses(p);
    const auto x = b->status();
    return std::abs(x.current_us[0] - p[0]) <= 1 && std::abs(x.current_us[2] - p[2]) <= 1;
  }, 3s));
  EXPECT_GT(bus.emulator.stats().dropped, 0u);
  EXPECT_GT(bus.emulator.stats().corrupted, 0u);
}

TEST(BusBackend, ASilentServoHoldsTheBusNamesItAndNothingRearms) {
  EmulatedBus bus(feetech_chain());
  auto b = make_bus_backend(port_of(bus), backend_options(bus::Protocol::feetech));
  b->connect(3s);
  arm(*b);
  bus::EmulatorOptions faults = bus.emulator.options();
  faults.silent_id = 3;
  bus.emulator.set_faults(faults);
  const auto t0 = Clock::now();
  ASSERT_TRUE(eventually([&] { return b->status().device == DeviceStatus::link_lost; }, 3s));
  EXPECT_GE(Clock::now() - t0, 450ms) << "not before the staleness limit (500 ms)";
  auto s = b->status();
  EXPECT_EQ(s.servo_stale_mask, 0b100);
  EXPECT_TRUE(s.servos[2].stale);
  EXPECT_GT(s.servos[2].missed, 0u);
  EXPECT_NE(b->last_error().find("servo id 3 (channel 2) silent"), std::string::npos) << b->last_error();
  // Held: targets are not forwarded, arm is refused, reset is refused while it is silent.
  const auto sent = s.targets_sent;
  std::array<double, kBackendChannels> p{};
  for (std::size_t i = 0; i < p.size(); ++i) p[i] = s.current_us[i] + 100;
  b->send_pulses(p);
  EXPECT_FALSE(b->arm().ok);
  const auto refused = b->reset();
  EXPECT_FALSE(refused.ok);
  EXPECT_NE(refused.message.find("servo id 3"), std::string::npos) << refused.message;
  // It answers again: still held until reset, and reset leaves it disarmed.
  faults.silent_id.reset();
  bus.emulator.set_faults(faults);
  ASSERT_TRUE(eventually([&] { return !b->status().servos[2].stale; }, 2s));
  EXPECT_EQ(b->status().device, DeviceStatus::link_lost) << "never leaves the hold by itself";
  EXPECT_EQ(b->status().targets_sent, sent);
  const auto r = b->reset();
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(b->status().device, DeviceStatus::disarmed);
  EXPECT_TRUE(eventually([&] {
    return bus.emulator.get(1, "Torque_Enable") == 0 && bus.emulator.get(2, "Torque_Enable") == 0 &&
           bus.emulator.get(3, "Torque_Enable") == 0;
  }, 1s));
}

TEST(BusBackend, DynamixelArmsWithTheGoalAtThePresentPosition) {
  bus::EmulatorOptions o;
  o.protocol = bus::Protocol::dynamixel;
  o.model = "xl330-m288";
  o.ids = {1, 2};
  o.initial_position_ticks = 1800;
  EmulatedBus bus(o);
  BusBackendOptions bo = backend_options(bus::Protocol::dynamixel, {1, 2});
  bo.model = "xl330";
  auto b = make_bus_backend(port_of(bus), bo);
  b->connect(3s);
  bus.emulator.set_position(2, 2300);  // moved by hand while disarmed
  ASSERT_TRUE(eventually([&] { return std::abs(b->status().current_us[1] - TickMap{}.us_from_ticks(2300)) < 0.5; }, 2s));
  arm(*b);
  EXPECT_EQ(bus.emulator.get(2, "Goal_Position"), 2300) << "goal := present before the torque came on";
  EXPECT_EQ(bus.emulator.get(1, "Goal_Position"), 1800);
  EXPECT_EQ(bus.emulator.get(1, "Torque_Enable"), 1);
  EXPECT_GT(bus.emulator.get(1, "Profile_Velocity"), 0);
  const auto r = b->estop();
  ASSERT_TRUE(r.ok) << r.message;
  // A broadcast: no reply to wait for, so the emulator gets it a moment later.
  EXPECT_TRUE(eventually([&] { return bus.emulator.get(1, "Torque_Enable") == 0 && bus.emulator.get(2, "Torque_Enable") == 0; }, 1s));
  EXPECT_EQ(b->status().device, DeviceStatus::estop);
}

// The map a calibration's bus fields give (calibration.hpp BusServoCalibration, e.g. from a
// LeRobot file): centre and range in the Present_Position frame of a servo holding a homing
// offset, for both protocols' offset signs. The backend reads the servo where that frame puts it,
// clamps goals to the range (and says so) and leaves the offset alone (no seam).
TEST(BusBackend, CalibrationTickRangeAndHomingFrameOnBothProtocols) {
  for (const bus::Protocol protocol : {bus::Protocol::feetech, bus::Protocol::dynamixel}) {
    const bool feetech = protocol == bus::Protocol::feetech;
    SCOPED_TRACE(feetech ? "feetech" : "dynamixel");
    bus::EmulatorOptions eo = feetech ? feetech_chain({1}) : bus::EmulatorOptions{};
    if (!feetech) {
      eo.protocol = protocol;
      eo.model = "xl430-w250";
      eo.ids = {1};
      eo.seed = 7;
      eo.time_constant_s = 0.02;
    }
    EmulatedBus bus(eo);
    constexpr int kOffset = 300;
    bus.emulator.poke(1, "Homing_Offset", kOffset);
    bus.emulator.set_position(1, 2048);  // refreshes Present_Position in the new frame
    // Actual 2048 reads 2048 - 300 (Feetech) or 2048 + 300 (Dynamixel).
    const double present0 = feetech ? 2048 - kOffset : 2048 + kOffset;
    ASSERT_EQ(bus.emulator.get(1, "Present_Position"), present0);
    BusBackendOptions o = backend_options(protocol, {1});
    const double center = present0 - 100;  // the servo starts 100 ticks above the centre
    o.center_tick[0] = center;
    o.min_tick[0] = center - 500;
    o.max_tick[0] = center + 600;
    o.frame_homing_offset[0] = kOffset;
    auto b = make_bus_backend(port_of(bus), o);
    b->connect(3s);  // throws BackendError naming what failed
    EXPECT_EQ(bus.emulator.get(1, "Homing_Offset"), kOffset) << "no seam in the travel: the offset stays";
    // Independently: servo_deg = 90 + (present - centre) * 360 / 4096.
    const TickMap plain{};
    const double us0 = plain.us_from_servo_deg(90 + 100 * 360.0 / 4096);
    ASSERT_TRUE(eventually([&] { return std::abs(b->status().current_us[0] - us0) < 0.5; }, 2s)) << b->status().current_us[0] << " vs " << us0;
    arm(*b);
    // A goal beyond the range (servo 180 deg = centre + 1024 ticks) stops at the range's end.
    std::array<double, kBackendChannels> p{};
    p.fill(1472);
    p[0] = plain.us_from_servo_deg(180);
    EXPECT_TRUE(eventually([&] {
      b->send_pulses(p);
      return std::abs(bus.emulator.get(1, "Present_Position") - (center + 600)) <= 1;
    }, 3s)) << bus.emulator.get(1, "Present_Position");
    EXPECT_EQ(b->status().last_clamp_mask & 1, 1);
    // Inside the range: servo 80 deg = centre - 10 * 4096 / 360.
    p[0] = plain.us_from_servo_deg(80);
    EXPECT_TRUE(eventually([&] {
      b->send_pulses(p);
      return std::abs(bus.emulator.get(1, "Present_Position") - (center - 10 * 4096.0 / 360)) <= 1;
    }, 3s)) << bus.emulator.get(1, "Present_Position");
    EXPECT_EQ(b->status().last_clamp_mask & 1, 0);
    b->disarm();
  }
}

}  // namespace
}  // namespace telearm::station
