// servo_response_model_test.cpp — the hobby-servo follower: mapping, rate limit, lag, hold.
#include "servo_response_model.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

namespace {

using telearm::avrsim::ServoResponseModel;
using telearm::avrsim::ServoResponseParams;

TEST(ServoResponseModel, MapsPulsesLinearlyAndClampsToTheRange) {
  ServoResponseModel m(ServoResponseParams{});
  EXPECT_DOUBLE_EQ(m.pulse_to_deg(500), 0.0);
  EXPECT_DOUBLE_EQ(m.pulse_to_deg(1500), 90.0);
  EXPECT_DOUBLE_EQ(m.pulse_to_deg(2500), 180.0);
  EXPECT_DOUBLE_EQ(m.pulse_to_deg(100), 0.0);
  EXPECT_DOUBLE_EQ(m.pulse_to_deg(3000), 180.0);
}

TEST(ServoResponseModel, LargeStepsSlewAtTheRatedSpeed) {
  ServoResponseParams p;
  p.initial_deg = 0;
  ServoResponseModel m(p);
  m.set_pulse(2500);  // 0 -> 180 deg at 400 deg/s: rate-limited for most of the way
  double t = 0;
  double prev = 0;
  while (t < 0.3) {
    m.advance(0.001);
    t += 0.001;
    EXPECT_LE(m.angle_deg() - prev, 400.0 * 0.001 + 1e-9);
    EXPECT_GE(m.angle_deg(), prev);
    prev = m.angle_deg();
  }
  // After 0.3 s a pure rate limit would be at 120 deg; the lag only makes it slower.
  EXPECT_LE(m.angle_deg(), 120.0 + 1e-9);
  EXPECT_GT(m.angle_deg(), 115.0);
  for (int i = 0; i < 1000; ++i) m.advance(0.001);
  EXPECT_NEAR(m.angle_deg(), 180.0, 1e-6);
}

TEST(ServoResponseModel, SmallStepsFollowTheFirstOrderLag) {
  ServoResponseParams p;
  p.initial_deg = 90;
  p.time_constant_s = 0.02;
  ServoResponseModel m(p);
  m.set_pulse(1500.0 + 2000.0 / 180.0);  // +1 deg: far below the rate limit
  m.advance(0.02);
  // One time constant: 1 - 1/e of the step, within the 1 ms explicit-integration error.
  EXPECT_NEAR(m.angle_deg() - 90.0, 1.0 - std::exp(-1.0), 0.01);
}

TEST(ServoResponseModel, ResultDoesNotDependOnHowTimeIsSliced) {
  ServoResponseParams p;
  p.initial_deg = 10;
  ServoResponseModel coarse(p), fine(p);
  coarse.set_pulse(2000);
  fine.set_pulse(2000);
  coarse.advance(0.1);
  for (int i = 0; i < 100; ++i) fine.advance(0.001);
  EXPECT_NEAR(coarse.angle_deg(), fine.angle_deg(), 1e-9);
}

TEST(ServoResponseModel, HoldsWithoutSignal) {
  ServoResponseModel m(ServoResponseParams{});
  m.set_pulse(2500);
  m.advance(0.1);
  const double at = m.angle_deg();
  m.set_pulse(std::nullopt);
  m.advance(1.0);
  EXPECT_DOUBLE_EQ(m.angle_deg(), at);
}

TEST(ServoResponseModel, RejectsNonsenseParameters) {
  ServoResponseParams p;
  p.seconds_per_60deg = 0;
  EXPECT_THROW(ServoResponseModel{p}, std::invalid_argument);
  p = {};
  p.max_pulse_us = p.min_pulse_us;
  EXPECT_THROW(ServoResponseModel{p}, std::invalid_argument);
}

}  // namespace
