// Model-based test of the firmware's state machine: seeded random sessions of every command
// (valid and invalid) and silences, checked after each action against a small reference model
// written from the state table of docs/protocol.md §5 — the reply (ACK or NACK and its reason),
// the state, whether outputs are on, the targets, and the watchdog's LINK_LOST timing.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <random>
#include <string>

#include "firmware/core/config_store.hpp"
#include "unit/firmware/firmware_rig.hpp"

namespace proto = telearm::protocol;
using telearm::testing::FirmwareRig;
using State = proto::DeviceState;

namespace {

struct Expect {
  bool ack = true;
  proto::NackReason reason = proto::NackReason::kCrc;
};

// The reference: what the document says the device does. It reads the device's current pulses
// (the model does not re-implement the rate limiter), nothing else.
class Model {
 public:
  explicit Model(FirmwareRig& rig) : rig_(rig), config_(telearm::fw::default_config()) {}

  State state = State::kDisarmed;
  bool outputs = false;
  std::array<uint16_t, proto::kServoCount> target{1500, 1500, 1500, 1500, 1500, 1500};
  uint32_t last_rx_ms = 0;

  const proto::DeviceConfig& config() const { return config_; }

  void hold() {
    for (uint8_t i = 0; i < proto::kServoCount; ++i) target[i] = rig_.fw().current_us(i);
  }
  // Every valid frame feeds the watchdog; called before applying the command's effect.
  void received() { last_rx_ms = rig_.hal.now_ms; }

  Expect arm(uint8_t version) {
    if (state == State::kEstop) return nack(proto::NackReason::kState);
    if (version != proto::kProtocolVersion) return nack(proto::NackReason::kVersion);
    if (state != State::kArmed) {
      hold();
      outputs = true;
      state = State::kArmed;
    }
    return {};
  }
  Expect disarm() {
    if (state == State::kEstop) return nack(proto::NackReason::kState);
    hold();
    state = State::kDisarmed;
    return {};
  }
  Expect estop() {
    hold();
    outputs = false;
    state = State::kEstop;
    return {};
  }
  Expect reset() {
    hold();
    state = State::kDisarmed;
    return {};
  }
  Expect set_targets(const proto::SetTargets& m) {
    if (state != State::kArmed) return nack(proto::NackReason::kState);
    for (uint8_t i = 0; i < m.count; ++i) {
      const auto& s = config_.servo[i];
      target[i] = std::clamp(m.target_us[i], s.min_us, s.max_us);
    }
    return {};
  }
  Expect config_set(const proto::DeviceConfig& c) {
    if (state == State::kArmed) return nack(proto::NackReason::kState);
    if (!proto::check_config(c).ok) return nack(proto::NackReason::kRange);
    for (uint8_t i = 0; i < proto::kServoCount; ++i) {
      const uint16_t p = rig_.fw().current_us(i);
      if (outputs && (p < c.servo[i].min_us || p > c.servo[i].max_us)) return nack(proto::NackReason::kRange);
    }
    config_ = c;
    config_changed = true;  // targets: the (clamped) held pulses, read after the exchange
    return {};
  }
  void advance_to(uint32_t now_ms) {
    if (state == State::kArmed && now_ms - last_rx_ms > config_.watchdog_ms) {
      state = State::kLinkLost;
      lost_by_watchdog = true;
    }
  }

  bool config_changed = false;
  bool lost_by_watchdog = false;

 private:
  static Expect nack(proto::NackReason r) { return Expect{false, r}; }
  FirmwareRig& rig_;
  proto::DeviceConfig config_;
};

proto::DeviceConfig random_config(std::mt19937& rng, bool valid) {
  proto::DeviceConfig c = telearm::fw::default_config();
  std::uniform_int_distribution<int> lo(450, 1400), hi(1600, 2550), speed(50, 20000);
  for (auto& s : c.servo) {
    s.min_us = static_cast<uint16_t>(lo(rng));
    s.max_us = static_cast<uint16_t>(hi(rng));
    s.home_us = static_cast<uint16_t>((s.min_us + s.max_us) / 2);
    s.max_speed_us_per_s = static_cast<uint16_t>(speed(rng));
  }
  c.watchdog_ms = static_cast<uint16_t>(std::uniform_int_distribution<int>(30, 400)(rng));
  c.telemetry_period_ms = static_cast<uint16_t>(rng() % 2 ? 0 : 100);
  if (!valid) c.servo[rng() % 6].min_us = 3000;
  return c;
}

}  // namespace

TEST(ControllerModel, RandomSessionsMatchTheDocumentedStateTable) {
  for (uint32_t seed = 1; seed <= 40; ++seed) {
    std::mt19937 rng(seed);
    FirmwareRig rig;
    Model model(rig);
    for (int action = 0; action < 400; ++action) {
      const unsigned pick = rng() % 100;
      bool sent = true;
      Expect expect;
      bool acked = false;
      proto::Nack got{};
      model.config_changed = false;
      if (pick < 12) {
        const uint8_t version = rng() % 10 == 0 ? 2 : proto::kProtocolVersion;
        proto::Arm a;
        a.protocol_version = version;
        model.received();
        expect = model.arm(version);
        got = rig.exchange(a, &acked);
      } else if (pick < 17) {
        model.received();
        expect = model.disarm();
        got = rig.exchange(proto::Disarm{}, &acked);
      } else if (pick < 21) {
        model.received();
        expect = model.estop();
        got = rig.exchange(proto::Estop{}, &acked);
      } else if (pick < 27) {
        model.received();
        expect = model.reset();
        got = rig.exchange(proto::Reset{}, &acked);
      } else if (pick < 37) {
        model.received();
        got = rig.exchange(proto::Heartbeat{}, &acked);
      } else if (pick < 62) {
        proto::SetTargets m;
        m.count = static_cast<uint8_t>(1 + rng() % 6);
        m.has_speed = rng() % 3 == 0;
        for (uint8_t i = 0; i < m.count; ++i) {
          m.target_us[i] = static_cast<uint16_t>(std::uniform_int_distribution<int>(300, 2700)(rng));
          m.speed_us_per_s[i] = static_cast<uint16_t>(rng() % 3000);
        }
        model.received();
        expect = model.set_targets(m);
        got = rig.exchange(m, &acked);
      } else if (pick < 67) {
        proto::ConfigSet cs;
        cs.config = random_config(rng, rng() % 4 != 0);
        model.received();
        expect = model.config_set(cs.config);
        got = rig.exchange(cs, &acked);
      } else {
        sent = false;
        uint32_t ms = 1 + rng() % 300;
        // A third of the silences end exactly on the watchdog boundary or one ms past it.
        const uint32_t boundary = model.last_rx_ms + model.config().watchdog_ms + (rng() % 2);
        if (rng() % 3 == 0 && boundary > rig.hal.now_ms) ms = boundary - rig.hal.now_ms;
        rig.run_ms(ms);
        model.advance_to(rig.hal.now_ms);
      }
      if (model.config_changed || model.lost_by_watchdog) {
        model.hold();
        model.lost_by_watchdog = false;
      }
      const std::string where = "seed " + std::to_string(seed) + " action " + std::to_string(action) +
                                " pick " + std::to_string(pick);
      if (sent) {
        ASSERT_EQ(acked, expect.ack) << where << " nack reason " << int(got.reason);
        if (!expect.ack) {
          ASSERT_EQ(got.reason, expect.reason) << where;
        }
      }
      ASSERT_EQ(rig.fw().state(), model.state) << where;
      ASSERT_EQ(rig.hal.outputs_on, model.outputs) << where;
      for (uint8_t i = 0; i < proto::kServoCount; ++i) {
        ASSERT_EQ(rig.fw().target_us(i), model.target[i]) << where << " servo " << int(i);
        const auto& s = model.config().servo[i];
        if (rig.hal.outputs_on) {
          ASSERT_GE(rig.hal.emitted_us(i), s.min_us) << where;
          ASSERT_LE(rig.hal.emitted_us(i), s.max_us) << where;
        }
      }
      rig.replies();
    }
  }
}
