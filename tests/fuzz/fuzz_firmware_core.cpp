// libFuzzer target: the firmware core on the host HAL, fed arbitrary bytes as its serial input
// while simulated time advances. Input byte 0 chooses the scenario (bits 0-2: ms of simulated
// time per received byte; bit 3: boot from a stored non-default configuration; bit 4: start
// with outputs held at home). After every loop iteration it checks the safety properties of
// docs/protocol.md §5:
//   - an emitted pulse is always inside the configured limits of its servo;
//   - an emitted pulse changes only when the device was ARMED, and by no more than the
//     configured max speed allows for the time that passed;
//   - outputs only switch on at boot (when configured) or on a received frame (ARM), and are
//     never on in ESTOP;
//   - a device that was not ARMED becomes ARMED only in an iteration that took in a frame.
#include <cstddef>
#include <cstdint>

#include "firmware/core/config_store.hpp"
#include "firmware/core/controller.hpp"
#include "firmware/hal/host/host_hal.hpp"
#include "fuzz/fuzz_invariant.hpp"

namespace proto = telearm::protocol;
namespace fw = telearm::fw;
using State = proto::DeviceState;

namespace {

proto::DeviceConfig stored_config(bool hold_home) {
  proto::DeviceConfig c = fw::default_config();
  for (uint8_t i = 0; i < proto::kServoCount; ++i) {
    c.servo[i].min_us = static_cast<uint16_t>(800 + 50 * i);
    c.servo[i].max_us = static_cast<uint16_t>(2200 - 50 * i);
    c.servo[i].home_us = static_cast<uint16_t>(1400 + 20 * i);
    c.servo[i].max_speed_us_per_s = static_cast<uint16_t>(300 + 700 * i);
  }
  c.watchdog_ms = 100;
  c.telemetry_period_ms = 20;
  c.flags = hold_home ? proto::kConfigFlagHoldHomeAtBoot : 0;
  return c;
}

class Checker {
 public:
  Checker(fw::HostHal& hal, fw::Controller<fw::HostHal>& core) : hal_(hal), core_(core) { snapshot(); }

  void after_step(uint32_t elapsed_ms) {
    const State state = core_.state();
    const proto::DeviceConfig& cfg = core_.config();
    INVARIANT(static_cast<uint8_t>(state) < proto::kDeviceStateCount, "state %d", int(state));
    INVARIANT(hal_.outputs_on == core_.outputs_on(), "HAL and core disagree on outputs");
    if (state == State::kEstop) INVARIANT(!hal_.outputs_on, "outputs on in ESTOP");
    const bool took_frames = core_.parser_stats().frames != frames_;
    if (state_ != State::kArmed && state == State::kArmed) {
      INVARIANT(took_frames, "became ARMED from state %d without receiving a frame", int(state_));
    }
    for (uint8_t i = 0; i < proto::kServoCount; ++i) {
      const proto::ServoConfig& s = cfg.servo[i];
      const uint16_t now = hal_.emitted_us(i);
      if (now != 0) {
        INVARIANT(now >= s.min_us && now <= s.max_us, "servo %u emits %u outside [%u, %u]", i, now,
                  s.min_us, s.max_us);
      }
      INVARIANT(core_.target_us(i) >= s.min_us && core_.target_us(i) <= s.max_us,
                "servo %u target %u outside [%u, %u]", i, core_.target_us(i), s.min_us, s.max_us);
      if (emitted_[i] == 0 && now != 0) {
        // Only ARM switches outputs on (it may be followed by DISARM in the same iteration).
        INVARIANT(took_frames, "servo %u switched on without a frame, state %d", i, int(state));
      }
      if (emitted_[i] != 0 && now != 0 && now != emitted_[i]) {
        INVARIANT(state_ == State::kArmed, "servo %u moved %u -> %u while in state %d", i,
                  emitted_[i], now, int(state_));
        const uint32_t delta = now > emitted_[i] ? now - emitted_[i] : emitted_[i] - now;
        const uint32_t allowed = (999u + uint32_t{s.max_speed_us_per_s} * elapsed_ms) / 1000u;
        INVARIANT(delta <= allowed, "servo %u moved %u us in %u ms (max %u us/s)", i, delta,
                  elapsed_ms, s.max_speed_us_per_s);
      }
    }
    snapshot();
  }

 private:
  void snapshot() {
    state_ = core_.state();
    frames_ = core_.parser_stats().frames;
    for (uint8_t i = 0; i < proto::kServoCount; ++i) emitted_[i] = hal_.emitted_us(i);
  }

  fw::HostHal& hal_;
  fw::Controller<fw::HostHal>& core_;
  State state_ = State::kDisarmed;
  uint32_t frames_ = 0;
  uint16_t emitted_[proto::kServoCount] = {};
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const uint8_t scenario = data[0];
  const uint32_t ms_per_byte = scenario & 0x07;
  fw::HostHal hal;
  if (scenario & 0x08) {
    uint8_t image[fw::kConfigImageSize];
    if (!fw::build_config_image(stored_config((scenario & 0x10) != 0), image)) std::abort();
    hal.eeprom_write(fw::kConfigEepromAddress, image, fw::kConfigImageSize);
  }
  fw::Controller<fw::HostHal> core(hal);
  core.boot();
  Checker check(hal, core);
  if (hal.outputs_on) {
    INVARIANT(scenario & 0x10, "outputs on at boot without the hold-home flag");
  }

  for (size_t i = 1; i < size; ++i) {
    hal.rx.push_back(data[i]);
    hal.now_ms += ms_per_byte;
    core.step();
    check.after_step(ms_per_byte);
  }
  // Then the host goes silent: a little motion, then one jump past the watchdog timeout (the
  // fuzzer may have configured up to 10 s), after which the device must no longer be armed.
  for (int ms = 0; ms < 50; ++ms) {
    hal.now_ms += 1;
    core.step();
    check.after_step(1);
  }
  const uint32_t jump = core.config().watchdog_ms + 1u;
  hal.now_ms += jump;
  core.step();
  check.after_step(jump);
  INVARIANT(core.state() != State::kArmed, "still ARMED %u ms after the last byte", jump + 50);
  return 0;
}
