// wall_clock_pacer_test.cpp — sleep-when-ahead pacing with an injected clock.
#include "wall_clock_pacer.hpp"

#include <gtest/gtest.h>

namespace {

using telearm::avrsim::WallClockPacer;
using namespace std::chrono_literals;

TEST(WallClockPacer, WaitsExactlyTheLeadOverTheWallClock) {
  WallClockPacer p(1.0);
  const auto t0 = WallClockPacer::Clock::time_point{} + 100s;
  p.start(0.0, t0);
  EXPECT_NEAR(p.wait_s(0.5, t0), 0.5, 1e-12);
  EXPECT_NEAR(p.wait_s(0.5, t0 + 200ms), 0.3, 1e-9);
  EXPECT_EQ(p.wait_s(0.5, t0 + 600ms), 0.0);
}

TEST(WallClockPacer, SpeedScalesSimulatedTime) {
  WallClockPacer p(4.0);
  const auto t0 = WallClockPacer::Clock::time_point{} + 1s;
  p.start(2.0, t0);
  // 4 s simulated ahead at 4x = 1 s of wall clock to wait.
  EXPECT_NEAR(p.wait_s(6.0, t0), 1.0, 1e-12);
  EXPECT_NEAR(p.wait_s(6.0, t0 + 500ms), 0.5, 1e-9);
}

TEST(WallClockPacer, SpeedZeroNeverWaits) {
  WallClockPacer p(0.0);
  p.start(0.0, WallClockPacer::Clock::time_point{});
  EXPECT_EQ(p.wait_s(1e6, WallClockPacer::Clock::time_point{}), 0.0);
}

TEST(WallClockPacer, ForgetsALagLongerThanTheLimitInsteadOfSprinting) {
  WallClockPacer p(1.0, 0.25);
  const auto t0 = WallClockPacer::Clock::time_point{} + 10s;
  p.start(0.0, t0);
  EXPECT_EQ(p.wait_s(0.0, t0 + 100ms), 0.0);  // 0.1 s behind: catch up, no rebase
  EXPECT_EQ(p.rebase_count(), 0u);
  EXPECT_EQ(p.wait_s(0.0, t0 + 1s), 0.0);  // 1 s behind: debt forgotten
  EXPECT_EQ(p.rebase_count(), 1u);
  // Paced again from the rebase point on.
  EXPECT_NEAR(p.wait_s(0.2, t0 + 1s), 0.2, 1e-9);
}

// The default forgets any lag over 20 ms: a sprint never squeezes more than that of the
// firmware's time, far inside its 250 ms link watchdog.
TEST(WallClockPacer, TheDefaultForgetsALagOverTwentyMilliseconds) {
  WallClockPacer p(1.0);
  const auto t0 = WallClockPacer::Clock::time_point{} + 10s;
  p.start(0.0, t0);
  EXPECT_EQ(p.wait_s(0.0, t0 + 15ms), 0.0);  // 15 ms behind: caught up
  EXPECT_EQ(p.rebase_count(), 0u);
  EXPECT_EQ(p.wait_s(0.0, t0 + 30ms), 0.0);  // 30 ms behind: forgotten
  EXPECT_EQ(p.rebase_count(), 1u);
  EXPECT_NEAR(p.wait_s(0.01, t0 + 30ms), 0.01, 1e-9);
}

TEST(WallClockPacer, RejectsNegativeSpeed) { EXPECT_THROW(WallClockPacer(-1.0), std::invalid_argument); }

}  // namespace
