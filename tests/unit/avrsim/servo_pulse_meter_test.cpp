// servo_pulse_meter_test.cpp — edge bookkeeping of ServoPulseMeter, on synthetic edge trains.
#include "servo_pulse_meter.hpp"

#include <gtest/gtest.h>

#include <random>

namespace {

using telearm::avrsim::ServoPulseMeter;
constexpr std::uint32_t kFcpu = 16000000;
constexpr std::uint64_t kCyclesPerUs = 16;

TEST(ServoPulseMeter, NothingBeforeTheFirstCompletePulse) {
  ServoPulseMeter m(kFcpu);
  EXPECT_FALSE(m.reading(0).pulse_us);
  m.on_level(1000, false);  // driven low at boot: not an edge
  m.on_level(2000, true);
  EXPECT_FALSE(m.reading(3000).pulse_us) << "rising edge alone is not a pulse";
  m.on_level(2000 + 1500 * kCyclesPerUs, false);
  EXPECT_DOUBLE_EQ(*m.reading(2000 + 1600 * kCyclesPerUs).pulse_us, 1500.0);
  EXPECT_FALSE(m.reading(2000 + 1600 * kCyclesPerUs).period_us) << "one rise gives no period";
}

TEST(ServoPulseMeter, RandomTrainsAreMeasuredToTheCycle) {
  std::mt19937_64 rng(42);
  std::uniform_int_distribution<std::uint64_t> width_us(500, 2500);
  std::uniform_int_distribution<std::uint64_t> jitter(0, 40);
  ServoPulseMeter m(kFcpu);
  std::uint64_t t = 12345;
  std::uint64_t prev_rise = 0;
  for (int i = 0; i < 1000; ++i) {
    const std::uint64_t rise = t + jitter(rng);
    const std::uint64_t w = width_us(rng) * kCyclesPerUs + jitter(rng);
    m.on_level(rise, true);
    m.on_level(rise + 3, true);  // repeated PORT writes with the same level are not edges
    m.on_level(rise + w, false);
    const auto r = m.reading(rise + w + 100);
    ASSERT_TRUE(r.pulse_us);
    EXPECT_DOUBLE_EQ(*r.pulse_us, static_cast<double>(w) / kCyclesPerUs);
    if (i > 0) {
      ASSERT_TRUE(r.period_us);
      EXPECT_DOUBLE_EQ(*r.period_us, static_cast<double>(rise - prev_rise) / kCyclesPerUs);
    }
    prev_rise = rise;
    t += 20000 * kCyclesPerUs;
  }
  EXPECT_EQ(m.pulse_count(), 1000u);
}

TEST(ServoPulseMeter, GoesStaleAfterTwoPeriodsWithoutPulses) {
  ServoPulseMeter m(kFcpu);
  const std::uint64_t period = 20000 * kCyclesPerUs;
  for (std::uint64_t k = 0; k < 3; ++k) {
    m.on_level(k * period, true);
    m.on_level(k * period + 1000 * kCyclesPerUs, false);
  }
  const std::uint64_t last_fall = 2 * period + 1000 * kCyclesPerUs;
  EXPECT_TRUE(m.reading(last_fall + 2 * period).pulse_us);
  EXPECT_FALSE(m.reading(last_fall + 2 * period + 1).pulse_us);
  EXPECT_FALSE(m.reading(2 * period + 2 * period + 1).period_us);
}

TEST(ServoPulseMeter, PinStuckHighReadsAsNoPulse) {
  ServoPulseMeter m(kFcpu);
  const std::uint64_t period = 20000 * kCyclesPerUs;
  m.on_level(0, true);
  m.on_level(1500 * kCyclesPerUs, false);
  m.on_level(period, true);  // rises, then never falls again
  EXPECT_TRUE(m.reading(period + 1000).pulse_us);
  EXPECT_FALSE(m.reading(period + 2 * period + 1).pulse_us);
}

}  // namespace
