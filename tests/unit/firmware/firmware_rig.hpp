// Test rig for the firmware core: a Controller on the host HAL plus helpers to send typed
// messages, advance simulated time one millisecond per loop iteration, and read back the
// device's replies as typed messages.
#ifndef TELEARM_TESTS_UNIT_FIRMWARE_FIRMWARE_RIG_HPP
#define TELEARM_TESTS_UNIT_FIRMWARE_FIRMWARE_RIG_HPP

#include <gtest/gtest.h>

#include <cstdint>
#include <memory>
#include <vector>

#include "firmware/core/controller.hpp"
#include "firmware/hal/host/host_hal.hpp"
#include "telearm/link/protocol/protocol.hpp"

namespace telearm::testing {

namespace proto = telearm::protocol;
using Firmware = fw::Controller<fw::HostHal>;

template <class Msg>
std::vector<uint8_t> frame_bytes(const Msg& m, uint8_t seq) {
  std::vector<uint8_t> out(proto::kMaxFrameSize);
  out.resize(proto::encode(m, seq, out.data(), out.size()));
  return out;
}

class FirmwareRig {
 public:
  FirmwareRig() { boot(); }

  void boot() {
    fw_ = std::make_unique<Firmware>(hal);
    fw_->boot();
  }
  // Power cycle: EEPROM kept, RAM and peripherals lost.
  void reboot() {
    hal.power_cycle();
    tx_parser_ = proto::FrameParser{};
    tx_seen_ = 0;
    boot();
  }

  Firmware& fw() { return *fw_; }

  template <class Msg>
  uint8_t send(const Msg& m) {
    const uint8_t s = seq_++;
    hal.push_rx(frame_bytes(m, s));
    return s;
  }
  void send_raw(const std::vector<uint8_t>& bytes) { hal.push_rx(bytes); }

  // Loop iterations at the current time until everything sent has been taken in (the firmware
  // takes at most kMaxBytesPerStep bytes per iteration).
  void step() {
    do {
      fw_->step();
    } while (!hal.rx.empty());
  }
  // ms loop iterations, one per simulated millisecond.
  void run_ms(uint32_t ms) {
    for (uint32_t i = 0; i < ms; ++i) {
      ++hal.now_ms;
      fw_->step();
    }
  }
  // Keeps the link alive for ms with a heartbeat every 50 ms.
  void run_ms_with_heartbeats(uint32_t ms) {
    for (uint32_t i = 0; i < ms; ++i) {
      if (hal.now_ms % 50 == 0) send(proto::Heartbeat{});
      ++hal.now_ms;
      fw_->step();
    }
  }

  // Every device frame sent since the last call.
  std::vector<proto::Frame> replies() {
    std::vector<proto::Frame> out;
    for (; tx_seen_ < hal.tx.size(); ++tx_seen_) {
      if (tx_parser_.feed(hal.tx[tx_seen_]) == proto::ParseStatus::kFrame) out.push_back(tx_parser_.frame());
      EXPECT_FALSE(tx_parser_.pending());
    }
    return out;
  }

  // Replies of one type since the last call (others are dropped).
  template <class Msg>
  std::vector<Msg> replies_of() {
    std::vector<Msg> out;
    for (const auto& f : replies()) {
      Msg m;
      if (proto::decode(f, m) == proto::DecodeStatus::kOk) out.push_back(m);
    }
    return out;
  }

  // Sends, runs one iteration, and returns the ACK or NACK for that frame (fails the test if
  // there is not exactly one).
  template <class Msg>
  proto::Nack exchange(const Msg& m, bool* acked) {
    const uint8_t s = send(m);
    step();
    int answers = 0;
    proto::Nack result{};
    for (const auto& f : replies()) {
      proto::Ack a;
      proto::Nack n;
      if (proto::decode(f, a) == proto::DecodeStatus::kOk && a.acked_seq == s) {
        ++answers;
        *acked = true;
        result = proto::Nack{a.acked_seq, a.acked_type, proto::NackReason::kCrc, a.detail};
      } else if (proto::decode(f, n) == proto::DecodeStatus::kOk && n.acked_seq == s) {
        ++answers;
        *acked = false;
        result = n;
      }
    }
    EXPECT_EQ(answers, 1) << "expected one ACK/NACK for seq " << int(s);
    return result;
  }
  // ACKed; returns the ACK's detail byte.
  template <class Msg>
  uint8_t expect_ack(const Msg& m) {
    bool acked = false;
    const proto::Nack r = exchange(m, &acked);
    EXPECT_TRUE(acked) << "NACK reason " << int(r.reason) << " detail " << int(r.detail);
    return r.detail;
  }
  template <class Msg>
  proto::Nack expect_nack(const Msg& m, proto::NackReason reason) {
    bool acked = true;
    const proto::Nack r = exchange(m, &acked);
    EXPECT_FALSE(acked);
    EXPECT_EQ(r.reason, reason);
    return r;
  }

  void arm() { expect_ack(proto::Arm{}); }

  static proto::SetTargets targets(std::initializer_list<uint16_t> us) {
    proto::SetTargets m;
    m.count = static_cast<uint8_t>(us.size());
    int i = 0;
    for (uint16_t u : us) m.target_us[i++] = u;
    return m;
  }

  fw::HostHal hal;

 private:
  std::unique_ptr<Firmware> fw_;
  proto::FrameParser tx_parser_;
  size_t tx_seen_ = 0;
  uint8_t seq_ = 1;
};

}  // namespace telearm::testing

#endif
