// RateLimitedPulse: exact distance after any chopping of time, no overshoot, both directions.
#include <gtest/gtest.h>

#include <cstdint>
#include <random>

#include "firmware/core/rate_limiter.hpp"

using telearm::fw::RateLimitedPulse;

TEST(RateLimiter, DistanceIsFloorOfSpeedTimesTimeHoweverTimeIsChopped) {
  std::mt19937 rng(42);
  for (int trial = 0; trial < 500; ++trial) {
    RateLimitedPulse p;
    p.current_us = 1000;
    p.target_us = 2500;
    p.speed_us_per_s = static_cast<uint16_t>(1 + rng() % 3000);
    uint32_t t = 0;
    while (t < 400) {
      const uint16_t dt = static_cast<uint16_t>(rng() % 7);  // includes zero-length steps
      p.advance(dt);
      t += dt;
      const uint32_t expected = std::min<uint32_t>(1000u + p.speed_us_per_s * t / 1000u, 2500u);
      ASSERT_EQ(p.current_us, expected) << "trial " << trial << " t " << t << " v " << p.speed_us_per_s;
    }
  }
}

TEST(RateLimiter, StopsExactlyAtTargetInBothDirections) {
  RateLimitedPulse p;
  p.current_us = 1500;
  p.target_us = 1200;
  p.speed_us_per_s = 1000;
  p.advance(299);
  EXPECT_EQ(p.current_us, 1201);
  p.advance(10);
  EXPECT_EQ(p.current_us, 1200);
  EXPECT_EQ(p.remainder, 0);
  EXPECT_FALSE(p.advance(100));
  EXPECT_EQ(p.current_us, 1200);
}

TEST(RateLimiter, LargeElapsedTimeNeitherOverflowsNorOvershoots) {
  RateLimitedPulse p;
  p.current_us = 500;
  p.target_us = 2500;
  p.speed_us_per_s = 65535;
  p.advance(60000);
  EXPECT_EQ(p.current_us, 2500);
}

TEST(RateLimiter, HoldFreezesWhereItIs) {
  RateLimitedPulse p;
  p.current_us = 1000;
  p.target_us = 2000;
  p.speed_us_per_s = 333;
  p.advance(10);  // 3.33 µs: 3 moved, 0.33 carried
  EXPECT_EQ(p.current_us, 1003);
  p.hold();
  EXPECT_EQ(p.target_us, 1003);
  EXPECT_FALSE(p.advance(1000));
  EXPECT_EQ(p.current_us, 1003);
}
