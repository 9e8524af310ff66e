// InputClock (src/telearm/server/input_clock.hpp) against links simulated with known delay,
// jitter, clock offset and stalls (seeded): the age it estimates against the true age, the
// jitter against RFC 3550's definition computed from the true delays, the drops (out of order,
// older than the time to live), and the documented window and scale rules. Then the server end
// to end with a WebSocket client: pings measured, the link report, replays refused.
#include <gtest/gtest.h>

#include "fake_station_api.hpp"
#include "telearm/api/commands.hpp"
#include "telearm/motion/teleop_servo.hpp"
#include "telearm/server/input_clock.hpp"
#include "telearm/server/web_server.hpp"
#include "ws_test_client.hpp"

#include <cmath>
#include <random>

namespace {

using namespace std::chrono_literals;
using telearm::server::InputClock;
using Clock = InputClock::Clock;
using nlohmann::json;

telearm::api::Message jog(std::uint64_t seq, double t_client_ms, std::optional<double> ttl_ms = std::nullopt) {
  json m = {{"type", "joint_jog"}, {"deg_s", {10, 0, 0, 0, 0}}, {"seq", seq}, {"t_client_ms", t_client_ms}};
  if (ttl_ms) m["ttl_ms"] = *ttl_ms;
  return telearm::api::decode(m, 5);
}

TEST(InputClock, TheServosBoundIsTheOneTheRulesUse) {
  EXPECT_DOUBLE_EQ(telearm::server::kMaxStaleAfterMs, telearm::motion::kMaxStaleAfterS * 1000);
  EXPECT_DOUBLE_EQ(InputClock::stale_after_ms_for(0), 100);
  EXPECT_DOUBLE_EQ(InputClock::stale_after_ms_for(20), 160);
  EXPECT_DOUBLE_EQ(InputClock::stale_after_ms_for(1000), 300);  // never more, whatever the jitter
  EXPECT_DOUBLE_EQ(InputClock::stale_after_ms_for(5, 140), 170);  // the gaps' rule wins
  EXPECT_DOUBLE_EQ(InputClock::stale_after_ms_for(5, 900), 300);  // and is bounded too
  EXPECT_DOUBLE_EQ(InputClock::speed_scale_for(-1), 1);          // not measured yet
  EXPECT_DOUBLE_EQ(InputClock::speed_scale_for(80), 1);
  EXPECT_DOUBLE_EQ(InputClock::speed_scale_for(250), 0.625);
  EXPECT_DOUBLE_EQ(InputClock::speed_scale_for(400), 0.25);
  EXPECT_DOUBLE_EQ(InputClock::speed_scale_for(2000), 0.25);
}

// A 50 Hz jog stream over a link with one-way delay d + U(0, j), a client clock 12345.6 s ahead,
// and a round trip measured by pings. The estimated age never undershoots the true age by more
// than the jitter's floor and tracks it; the jitter estimate matches RFC 3550 on the true delays.
TEST(InputClock, AgeAndJitterFollowTheSimulatedLink) {
  for (const double d_ms : {0.0, 100.0, 250.0}) {
    std::mt19937_64 rng(1000 + static_cast<unsigned>(d_ms));
    std::uniform_real_distribution<double> jitter(0, 50);
    InputClock clock;
    const Clock::time_point t0 = Clock::now();
    const double offset_ms = 12'345'600;
    double last_true = -1, rfc_j = 0;
    double worst_error = 0;
    std::uint64_t seq = 0;
    for (int i = 0; i < 1000; ++i) {
      const double send_ms = i * 20.0;
      if (i % 25 == 0) clock.on_pong(std::chrono::microseconds(static_cast<long>((2 * d_ms + jitter(rng)) * 1000)), t0 + std::chrono::milliseconds(static_cast<long>(send_ms)));
      const double delay = d_ms + jitter(rng);
      const Clock::time_point arrival = t0 + std::chrono::microseconds(static_cast<long>((send_ms + delay) * 1000));
      const auto v = clock.judge(jog(++seq, send_ms + offset_ms), arrival);
      ASSERT_TRUE(v.accepted) << v.why;
      if (last_true >= 0) rfc_j += (std::abs(delay - last_true) - rfc_j) / 16;
      last_true = delay;
      if (i > 100) worst_error = std::max(worst_error, std::abs(v.age_ms - delay));
      EXPECT_GT(v.timing.stale_after_s, 0.099);
      EXPECT_LE(v.timing.stale_after_s, 0.3);
    }
    // The fastest trip is taken as half the smallest round trip: the error is within the jitter.
    EXPECT_LT(worst_error, 55) << "delay " << d_ms;
    EXPECT_NEAR(clock.stats().jitter_ms, rfc_j, 1e-2) << "delay " << d_ms;  // arrivals are whole microseconds
    EXPECT_GT(clock.stats().jitter_ms, 5);  // U(0, 50): RFC 3550 gives about 16.7
    EXPECT_LT(clock.stats().jitter_ms, 30);
    EXPECT_NEAR(clock.stats().speed_scale, InputClock::speed_scale_for(clock.stats().rtt_min_ms), 1e-12);
  }
}

TEST(InputClock, AStallsQueuedInputsAreDroppedAndTheStreamResumes) {
  InputClock clock;
  const Clock::time_point t0 = Clock::now();
  clock.on_pong(200ms, t0);
  std::uint64_t seq = 0;
  auto at = [&](double ms) { return t0 + std::chrono::microseconds(static_cast<long>(ms * 1000)); };
  for (int i = 0; i < 100; ++i) ASSERT_TRUE(clock.judge(jog(++seq, i * 20.0), at(i * 20.0 + 100)).accepted);
  // 800 ms stall: the inputs sent during it all arrive when it ends.
  int dropped = 0, accepted = 0;
  for (int i = 100; i < 140; ++i) {
    const double send = i * 20.0, arrive = std::max(send + 100, 2000.0 + 800 + 100);
    const auto v = clock.judge(jog(++seq, send), at(arrive));
    if (v.accepted) {
      ++accepted;
    } else {
      ++dropped;
      EXPECT_NE(v.why.find("time to live is 500 ms"), std::string::npos) << v.why;
    }
  }
  EXPECT_GT(dropped, 10);  // those older than 500 ms
  EXPECT_GT(accepted, 10);
  EXPECT_EQ(clock.stats().dropped_old, static_cast<std::uint64_t>(dropped));
  // The client's own TTL counts, and the age includes the one-way trip (half the 200 ms round
  // trip): 150 ms passes an input on time (100 ms old) and drops one 120 ms late (220 ms).
  const auto late = clock.judge(jog(++seq, 5000, 150.0), at(5000 + 100 + 120));
  EXPECT_FALSE(late.accepted);
  EXPECT_NEAR(late.age_ms, 220, 1e-3);
  const auto on_time = clock.judge(jog(++seq, 5100, 150.0), at(5100 + 100));
  EXPECT_TRUE(on_time.accepted) << on_time.why;
  EXPECT_NEAR(on_time.age_ms, 100, 1e-3);
}

// A sender whose timer runs late now and then (a busy browser): the window follows its gaps.
TEST(InputClock, AnIrregularSenderGetsAWiderWindowWithinTheBound) {
  std::mt19937_64 rng(77);
  std::uniform_real_distribution<double> u(0, 1);
  InputClock steady, irregular;
  const Clock::time_point t0 = Clock::now();
  double t_steady = 0, t_irr = 0, w_steady = 0, w_irr = 0;
  for (int i = 1; i <= 500; ++i) {
    t_steady += 40;
    t_irr += u(rng) < 0.1 ? 140 : 40;  // one send in ten 100 ms late
    const auto at = [&](double ms) { return t0 + std::chrono::microseconds(static_cast<long>(ms * 1000)); };
    w_steady = steady.judge(jog(static_cast<std::uint64_t>(i), t_steady), at(t_steady + 5)).timing.stale_after_s;
    w_irr = irregular.judge(jog(static_cast<std::uint64_t>(i), t_irr), at(t_irr + 5)).timing.stale_after_s;
  }
  EXPECT_NEAR(w_steady, 0.1, 1e-9);    // a regular 25 Hz stream keeps the servo's 100 ms
  EXPECT_NEAR(w_irr, 0.140 + 0.030, 1e-6);  // late sends widen it past their 140 ms gaps...
  EXPECT_LE(w_irr, 0.3);               // ...never past the bound
  EXPECT_NEAR(irregular.stats().longest_gap_ms, 140, 1e-3);
}

TEST(InputClock, OutOfOrderAndRepeatedInputsAreDropped) {
  InputClock clock;
  const auto t = Clock::now();
  EXPECT_TRUE(clock.judge(jog(5, 0), t).accepted);
  const auto again = clock.judge(jog(5, 1), t);
  EXPECT_FALSE(again.accepted);
  EXPECT_NE(again.why.find("seq 5 after 5"), std::string::npos) << again.why;
  EXPECT_FALSE(clock.judge(jog(4, 2), t).accepted);
  EXPECT_TRUE(clock.judge(jog(6, 3), t).accepted);
  EXPECT_EQ(clock.stats().dropped_out_of_order, 2U);
  // Without timing fields a message is judged on nothing and keeps the servo's own window.
  const auto plain = clock.judge(telearm::api::decode(json{{"type", "joint_jog"}, {"deg_s", {1, 0, 0, 0, 0}}}, 5), t);
  EXPECT_TRUE(plain.accepted);
  EXPECT_EQ(plain.timing.stale_after_s, 0);
}

TEST(InputClock, BadTimingFieldsAreRefusedByTheRegistry) {
  auto error_of = [](json m) {
    try {
      telearm::api::decode(m, 5);
    } catch (const telearm::api::DecodeError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const json base = {{"type", "joint_jog"}, {"deg_s", {1, 0, 0, 0, 0}}};
  json m = base;
  m["seq"] = -1;
  EXPECT_NE(error_of(m).find("\"seq\": expected the client's message counter"), std::string::npos) << error_of(m);
  m = base;
  m["t_client_ms"] = "now";
  EXPECT_NE(error_of(m).find("t_client_ms"), std::string::npos);
  m = base;
  m["ttl_ms"] = 5000;
  EXPECT_NE(error_of(m).find("10..1000 ms, got"), std::string::npos) << error_of(m);
}

// End to end: the server pings, a Beast client answers (as browsers do), the link report comes
// with a measured round trip, and a replayed input is refused as stale_input while the next
// counter passes.
TEST(InputClockServer, PingsAreMeasuredAndReplayedInputsRefused) {
  telearm::testing::FakeStationApi station;
  telearm::server::ServerOptions o;
  o.port = 0;
  o.token = "0123456789abcdef0123456789abcdef";
  telearm::server::WebServer server(o, station);
  const unsigned short port = server.start();
  telearm::testing::WsClient c;
  ASSERT_EQ(c.connect(port, "/ws?token=" + o.token), 101U);
  ASSERT_TRUE(c.wait_type("welcome"));
  const auto link = c.wait_type("link", 5000ms);
  ASSERT_TRUE(link.has_value());
  EXPECT_TRUE((*link)["rtt_ms"].is_number());
  EXPECT_GE((*link)["rtt_ms"].get<double>(), 0);
  EXPECT_LT((*link)["rtt_ms"].get<double>(), 2000);
  EXPECT_NEAR((*link)["speed_scale"].get<double>(), InputClock::speed_scale_for((*link)["rtt_min_ms"].get<double>()), 1e-3);
  c.send({{"type", "lease"}, {"action", "take"}, {"id", 1}});
  ASSERT_TRUE(c.wait_reply(1));
  c.send({{"type", "heartbeat"}, {"id", 2}, {"seq", 10}, {"t_client_ms", 1000.0}});
  const auto ok = c.wait_reply(2);
  ASSERT_TRUE(ok);
  EXPECT_TRUE((*ok)["ok"].get<bool>());
  c.send({{"type", "heartbeat"}, {"id", 3}, {"seq", 10}, {"t_client_ms", 1001.0}});
  const auto replay = c.wait_reply(3);
  ASSERT_TRUE(replay);
  EXPECT_FALSE((*replay)["ok"].get<bool>());
  EXPECT_EQ((*replay)["code"], "stale_input");
  c.send({{"type", "heartbeat"}, {"id", 4}, {"seq", 11}, {"t_client_ms", 1002.0}});
  const auto next = c.wait_reply(4);
  ASSERT_TRUE(next);
  EXPECT_TRUE((*next)["ok"].get<bool>());
}

}  // namespace
