// The firmware's behaviour, independent of the chip: protocol v1 dispatch, the device state
// machine (DISARMED / ARMED / LINK_LOST / ESTOP), clamping to configured limits, rate-limited
// motion, the link watchdog, telemetry and the persistent configuration. A template over the
// HAL (core/hal.hpp) so the identical code runs on the ATmega328P, in host unit tests and under
// libFuzzer. No STL, heap or exceptions: it is compiled by avr-gcc 5.4 at -std=c++14.
#ifndef TELEARM_FIRMWARE_CORE_CONTROLLER_HPP
#define TELEARM_FIRMWARE_CORE_CONTROLLER_HPP

#include <stddef.h>
#include <stdint.h>

#include "firmware/core/config_store.hpp"
#include "firmware/core/firmware_info.hpp"
#include "firmware/core/hal.hpp"
#include "firmware/core/rate_limiter.hpp"
#include "telearm/link/protocol/protocol.hpp"

#if defined(TELEARM_FW_LEADER) && TELEARM_FW_LEADER
#define TELEARM_FW_IS_LEADER 1
#else
#define TELEARM_FW_IS_LEADER 0
#endif

namespace telearm {
namespace fw {

// A partial frame older than this is abandoned (a maximal 72-byte frame takes 6.3 ms at 115200).
constexpr uint8_t kInterByteTimeoutMs = 10;
// Bytes taken from the RX ring per loop iteration: bounds the loop time under a byte flood so
// motion, the watchdog and telemetry keep running (the ring holds the rest).
constexpr uint8_t kMaxBytesPerStep = 32;

template <class Hal>
class Controller {
 public:
  explicit Controller(Hal& hal) : hal_(hal) {}

  // Power-on: load the configuration (defaults if the EEPROM image is bad), start DISARMED with
  // every servo's current pulse at its home and the outputs off — or holding home, if the
  // configuration asks. Never a sweep: nothing moves before ARM and SET_TARGETS.
  void boot() {
    config_ok_ = load_config(hal_, config_);
    watchdog_reset_ = hal_.reset_was_watchdog();
    const uint32_t now = hal_.millis();
    last_valid_rx_ms_ = now;
    last_motion_ms_ = now;
    last_byte_ms_ = now;
    last_telemetry_ms_ = now;
    for (uint8_t i = 0; i < proto::kServoCount; ++i) {
      RateLimitedPulse& s = servo_[i];
      s.current_us = config_.servo[i].home_us;
      s.speed_us_per_s = config_.servo[i].max_speed_us_per_s;
      s.hold();
      hal_.servo_write(i, s.current_us);
    }
    // The leader drives no servo, whatever its EEPROM says.
    set_outputs(!TELEARM_FW_IS_LEADER && (config_.flags & proto::kConfigFlagHoldHomeAtBoot) != 0);
    state_ = proto::DeviceState::kDisarmed;
  }

  // One main-loop iteration; never blocks (except a CONFIG_SET's EEPROM write).
  void step() {
    const uint16_t t0 = hal_.micros16();
    hal_.watchdog_kick();
    now_ = hal_.millis();

    // Order matters. The watchdog and the motion for the interval that just ended come first,
    // with the targets that held during it, so a command received now moves from now on (after
    // t ms a servo has moved exactly speed x t) and a stale target never gets a step after the
    // watchdog expired. Frames are handled after that.
    if (state_ == proto::DeviceState::kArmed && now_ - last_valid_rx_ms_ > config_.watchdog_ms) {
      hold_all();
      enter(proto::DeviceState::kLinkLost);
    }
    update_motion();

    bool got_byte = false;
    for (uint8_t i = 0; i < kMaxBytesPerStep; ++i) {
      uint8_t byte;
      if (!hal_.uart_read(byte)) break;
      got_byte = true;
      handle_byte(byte);
    }
    if (got_byte) {
      last_byte_ms_ = now_;
    } else if (!parser_.idle() && now_ - last_byte_ms_ >= kInterByteTimeoutMs) {
      handle_status(parser_.abandon());
      drain_parser();
    }
    overruns_ += hal_.uart_take_overruns();
    uart_framing_errors_ += hal_.uart_take_framing_errors();

    if (config_.telemetry_period_ms != 0 &&
        now_ - last_telemetry_ms_ >= config_.telemetry_period_ms) {
      if (send_telemetry()) last_telemetry_ms_ = now_;
    }
#if TELEARM_FW_IS_LEADER
    update_leader_stream();
#endif

    const uint16_t loop_us = static_cast<uint16_t>((hal_.micros16() - t0) & kMicros16Mask);
    if (loop_us > loop_time_max_us_) loop_time_max_us_ = loop_us;
  }

  // ---- observers (telemetry content; tests and the fuzzer check invariants with these) ----
  proto::DeviceState state() const { return state_; }
  bool outputs_on() const { return outputs_on_; }
  uint16_t current_us(uint8_t ch) const { return servo_[ch].current_us; }
  uint16_t target_us(uint8_t ch) const { return servo_[ch].target_us; }
  const proto::DeviceConfig& config() const { return config_; }
  bool config_from_defaults() const { return !config_ok_; }
  const proto::ParserStats& parser_stats() const { return parser_.stats(); }
  uint32_t tx_dropped() const { return tx_dropped_; }

  proto::Telemetry telemetry() const {
    proto::Telemetry t;
    t.state = state_;
    t.flags = static_cast<uint8_t>((outputs_on_ ? proto::kTelemetryFlagOutputsOn : 0) |
                                   (config_ok_ ? 0 : proto::kTelemetryFlagConfigDefaults) |
                                   (watchdog_reset_ ? proto::kTelemetryFlagWatchdogReset : 0));
    for (uint8_t i = 0; i < proto::kServoCount; ++i) {
      t.servo[i].commanded_us = servo_[i].target_us;
      t.servo[i].current_us = servo_[i].current_us;
    }
    const proto::ParserStats& p = parser_.stats();
    t.good_frames = p.frames;
    t.crc_errors = p.crc_errors;
    t.framing_errors = p.length_errors + p.truncated + p.junk_runs + uart_framing_errors_;
    t.overruns = overruns_;
    t.loop_time_max_us = loop_time_max_us_;
    t.uptime_ms = now_;
    const uint32_t age = now_ - last_valid_rx_ms_;
    t.rx_age_ms = age > 0xFFFFu ? static_cast<uint16_t>(0xFFFFu) : static_cast<uint16_t>(age);
    return t;
  }

 private:
  void handle_byte(uint8_t byte) {
    // The thesis host's lone "say who you are": only between frames, where it cannot be data.
    if (byte == proto::kLegacyWhoAreYou && parser_.idle()) {
      send_identify(0);
      return;
    }
    handle_status(parser_.feed(byte));
    drain_parser();
  }

  void drain_parser() {
    while (parser_.pending()) handle_status(parser_.poll());
  }

  void handle_status(proto::ParseStatus status) {
    if (status == proto::ParseStatus::kFrame) dispatch(parser_.frame());
  }

  void dispatch(const proto::Frame& f) {
    // Any frame with a good CRC proves the link alive, even one that is then refused.
    last_valid_rx_ms_ = now_;
    switch (static_cast<proto::MsgType>(f.type)) {
      case proto::MsgType::kIdentify: {
        proto::Identify m;
        if (check(f, proto::decode(f, m))) {
          send_identify(f.seq);
          start_leader_stream();
        }
        return;
      }
      case proto::MsgType::kHeartbeat: {
        proto::Heartbeat m;
        if (check(f, proto::decode(f, m))) {
          send_ack(f, 0);
          start_leader_stream();
        }
        return;
      }
      case proto::MsgType::kSetTargets:
      case proto::MsgType::kSetTargetsSpeed: {
        proto::SetTargets m;
        if (check(f, proto::decode(f, m))) on_set_targets(f, m);
        return;
      }
      case proto::MsgType::kArm: {
        proto::Arm m;
        if (check(f, proto::decode(f, m))) on_arm(f, m);
        return;
      }
      case proto::MsgType::kDisarm: {
        proto::Disarm m;
        if (!check(f, proto::decode(f, m))) return;
        if (state_ == proto::DeviceState::kEstop) {
          send_nack(f, proto::NackReason::kState, static_cast<uint8_t>(state_));
          return;
        }
        hold_all();
        enter(proto::DeviceState::kDisarmed);
        send_ack(f, 0);
        return;
      }
      case proto::MsgType::kEstop: {
        proto::Estop m;
        if (!check(f, proto::decode(f, m))) return;
        hold_all();
        set_outputs(false);
        enter(proto::DeviceState::kEstop);
        send_ack(f, 0);
        return;
      }
      case proto::MsgType::kReset: {
        proto::Reset m;
        if (!check(f, proto::decode(f, m))) return;
        hold_all();
        enter(proto::DeviceState::kDisarmed);  // never armed: arming is always explicit
        send_ack(f, 0);
        return;
      }
      case proto::MsgType::kConfigGet: {
        proto::ConfigGet m;
        if (!check(f, proto::decode(f, m))) return;
        proto::ConfigReply r;
        r.req_seq = f.seq;
        r.config = config_;
        send(proto::encode(r, tx_seq_, tx_, sizeof tx_));
        return;
      }
      case proto::MsgType::kConfigSet: {
        proto::ConfigSet m;
        if (check(f, proto::decode(f, m))) on_config_set(f, m.config);
        return;
      }
      default:
        break;
    }
    send_nack(f, proto::NackReason::kUnknownType, 0);
  }

  // NACKs a frame whose payload did not decode; true when it did.
  bool check(const proto::Frame& f, proto::DecodeStatus s) {
    if (s == proto::DecodeStatus::kOk) return true;
    send_nack(f, proto::nack_reason_for(s), 0xFF);
    return false;
  }

  void on_set_targets(const proto::Frame& f, const proto::SetTargets& m) {
    if (state_ != proto::DeviceState::kArmed) {
      send_nack(f, proto::NackReason::kState, static_cast<uint8_t>(state_));
      return;
    }
    uint8_t clamped = 0;
    for (uint8_t i = 0; i < m.count; ++i) {
      const proto::ServoConfig& c = config_.servo[i];
      uint16_t t = m.target_us[i];
      if (t < c.min_us) t = c.min_us;
      if (t > c.max_us) t = c.max_us;
      if (t != m.target_us[i]) clamped = static_cast<uint8_t>(clamped | (1u << i));
      servo_[i].target_us = t;
      const uint16_t requested = m.has_speed ? m.speed_us_per_s[i] : 0;
      servo_[i].speed_us_per_s =
          (requested != 0 && requested < c.max_speed_us_per_s) ? requested : c.max_speed_us_per_s;
    }
    send_ack(f, clamped);
  }

  void on_arm(const proto::Frame& f, const proto::Arm& m) {
#if TELEARM_FW_IS_LEADER
    // The leader only reads its potentiometers: it drives no servo and never arms.
    (void)m;
    send_nack(f, proto::NackReason::kState, static_cast<uint8_t>(state_));
    return;
#endif
    if (state_ == proto::DeviceState::kEstop) {
      send_nack(f, proto::NackReason::kState, static_cast<uint8_t>(state_));
      return;
    }
    if (m.protocol_version != proto::kProtocolVersion) {
      send_nack(f, proto::NackReason::kVersion, proto::kProtocolVersion);
      return;
    }
    if (state_ != proto::DeviceState::kArmed) {
      // Arming never moves: outputs resume at the held pulse and only a new SET_TARGETS moves.
      hold_all();
      last_motion_ms_ = now_;
      set_outputs(true);
      enter(proto::DeviceState::kArmed);
    }
    send_ack(f, 0);  // a retransmitted ARM while armed is acknowledged and changes nothing
  }

  void on_config_set(const proto::Frame& f, const proto::DeviceConfig& c) {
    if (state_ == proto::DeviceState::kArmed) {
      send_nack(f, proto::NackReason::kState, static_cast<uint8_t>(state_));
      return;
    }
    const proto::ConfigCheck ok = proto::check_config(c);
    if (!ok.ok) {
      send_nack(f, proto::NackReason::kRange, ok.servo);
      return;
    }
    // Applying limits that exclude a held pulse would move the servo while not armed.
    for (uint8_t i = 0; i < proto::kServoCount; ++i) {
      const uint16_t p = servo_[i].current_us;
      if (outputs_on_ && (p < c.servo[i].min_us || p > c.servo[i].max_us)) {
        send_nack(f, proto::NackReason::kRange, i);
        return;
      }
    }
    if (!save_config(hal_, c)) {
      send_nack(f, proto::NackReason::kStorage, 0);
      return;
    }
    config_ = c;
    config_ok_ = true;
    for (uint8_t i = 0; i < proto::kServoCount; ++i) {
      RateLimitedPulse& s = servo_[i];
      // Outputs off: nothing is emitted, so bring the held value inside the new limits.
      if (s.current_us < c.servo[i].min_us) s.current_us = c.servo[i].min_us;
      if (s.current_us > c.servo[i].max_us) s.current_us = c.servo[i].max_us;
      s.speed_us_per_s = c.servo[i].max_speed_us_per_s;
      s.hold();
      hal_.servo_write(i, s.current_us);
    }
    // The EEPROM write may have taken a while: do not count it as link silence.
    now_ = hal_.millis();
    last_valid_rx_ms_ = now_;
    send_ack(f, 0);
  }

  void update_motion() {
    uint32_t elapsed = now_ - last_motion_ms_;
    if (elapsed == 0) return;
    last_motion_ms_ = now_;
    if (state_ != proto::DeviceState::kArmed) return;
    if (elapsed > 60000u) elapsed = 60000u;
    for (uint8_t i = 0; i < proto::kServoCount; ++i) {
      if (servo_[i].advance(static_cast<uint16_t>(elapsed))) hal_.servo_write(i, servo_[i].current_us);
    }
  }

  void hold_all() {
    for (uint8_t i = 0; i < proto::kServoCount; ++i) servo_[i].hold();
  }

  void set_outputs(bool on) {
    outputs_on_ = on;
    hal_.servo_enable(on);
  }

  // State changes are reported at once, not at the next telemetry period.
  void enter(proto::DeviceState s) {
    if (s == state_) return;
    state_ = s;
    send_telemetry();
  }

  void send_identify(uint8_t req_seq) {
    proto::IdentifyReply r;
    r.req_seq = req_seq;
    r.fw_major = kFirmwareMajor;
    r.fw_minor = kFirmwareMinor;
    r.fw_patch = kFirmwarePatch;
    r.servo_count = proto::kServoCount;
    for (uint8_t i = 0; i < proto::kDeviceNameSize && kDeviceName[i] != '\0'; ++i) {
      r.name[i] = kDeviceName[i];
    }
    for (uint8_t i = 0; i < proto::kServoCount; ++i) {
      r.limits[i].min_us = config_.servo[i].min_us;
      r.limits[i].max_us = config_.servo[i].max_us;
    }
    send(proto::encode(r, tx_seq_, tx_, sizeof tx_));
  }

  void send_ack(const proto::Frame& f, uint8_t detail) {
    proto::Ack a;
    a.acked_seq = f.seq;
    a.acked_type = f.type;
    a.detail = detail;
    send(proto::encode(a, tx_seq_, tx_, sizeof tx_));
  }

  void send_nack(const proto::Frame& f, proto::NackReason reason, uint8_t detail) {
    proto::Nack n;
    n.acked_seq = f.seq;
    n.acked_type = f.type;
    n.reason = reason;
    n.detail = detail;
    send(proto::encode(n, tx_seq_, tx_, sizeof tx_));
  }

  // Leader: LEADER_SAMPLE every kLeaderSamplePeriodMs from the first IDENTIFY or HEARTBEAT on
  // (a silent host is never flooded) until the host's frames stop for watchdog_ms, as an armed
  // follower's watchdog would; then nothing until the next IDENTIFY or HEARTBEAT. A no-op in
  // the follower build.
  void start_leader_stream() {
#if TELEARM_FW_IS_LEADER
    if (!streaming_) {
      streaming_ = true;
      last_sample_ms_ = now_ - proto::kLeaderSamplePeriodMs;  // the first sample at once
    }
#endif
  }

#if TELEARM_FW_IS_LEADER
  void update_leader_stream() {
    if (!streaming_) return;
    if (now_ - last_valid_rx_ms_ > config_.watchdog_ms) {
      streaming_ = false;
      return;
    }
    if (now_ - last_sample_ms_ < proto::kLeaderSamplePeriodMs) return;
    proto::LeaderSample m;
    m.sample_seq = sample_seq_;
    hal_.adc_read(m.counts);
    m.uptime_ms = now_;
    if (!send(proto::encode(m, tx_seq_, tx_, sizeof tx_))) return;  // TX full: retry next loop
    ++sample_seq_;
    // On the 5 ms grid, so the average rate is exact; a loop that fell a period behind (an
    // EEPROM write) restarts the grid instead of sending a burst.
    last_sample_ms_ += proto::kLeaderSamplePeriodMs;
    if (now_ - last_sample_ms_ >= proto::kLeaderSamplePeriodMs) last_sample_ms_ = now_;
  }
#endif

  bool send_telemetry() {
    const bool sent = send(proto::encode(telemetry(), tx_seq_, tx_, sizeof tx_));
    if (sent) loop_time_max_us_ = 0;
    return sent;
  }

  // Whole frames or nothing: a frame that does not fit in the TX buffer is dropped (and
  // counted), since the host retransmits and telemetry is periodic.
  bool send(size_t length) {
    if (length == 0 || !hal_.uart_write(tx_, static_cast<uint8_t>(length))) {
      ++tx_dropped_;
      return false;
    }
    ++tx_seq_;
    return true;
  }

  Hal& hal_;
  proto::DeviceConfig config_;
  bool config_ok_ = false;
  bool watchdog_reset_ = false;
  proto::DeviceState state_ = proto::DeviceState::kDisarmed;
  bool outputs_on_ = false;
  RateLimitedPulse servo_[proto::kServoCount];
  proto::FrameParser parser_;
  uint8_t tx_[proto::kMaxFrameSize] = {};
  uint8_t tx_seq_ = 0;
  uint32_t now_ = 0;
  uint32_t last_valid_rx_ms_ = 0;
  uint32_t last_motion_ms_ = 0;
  uint32_t last_byte_ms_ = 0;
  uint32_t last_telemetry_ms_ = 0;
  uint32_t overruns_ = 0;
  uint32_t uart_framing_errors_ = 0;
  uint32_t tx_dropped_ = 0;
  uint16_t loop_time_max_us_ = 0;
#if TELEARM_FW_IS_LEADER
  bool streaming_ = false;
  uint16_t sample_seq_ = 0;
  uint32_t last_sample_ms_ = 0;
#endif
};

}  // namespace fw
}  // namespace telearm

#endif
