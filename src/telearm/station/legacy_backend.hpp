// legacy_backend.hpp — `legacy:DEV`: an unmodified thesis controller (docs/thesis.md §4, "BotProtocol
// v0.2") behind the RobotBackend interface, via link::LegacyThesisLink.
//
// That protocol has no telemetry, no e-stop, no disarm and no watchdog, so everything the
// interface reports beyond "packet confirmed" is the host's own bookkeeping:
//  - arm / disarm / estop / reset only gate what the sender forwards; the device keeps driving
//    its servos (outputs_on stays true) and a sweep in progress always runs to its end;
//  - current_us is the assumed position: linear from the previous target to the confirmed one
//    over the firmware's blocking sweep time (0.9 x euclidean degrees x 10 ms);
//  - pulses become whole servo degrees with the Arduino Servo map, 544..2400 µs over 0..180°;
//    outside that range a channel is clamped and reported in last_clamp_mask.
// The sender thread paces packets: never one while the device sweeps (it reads nothing then).
#pragma once

#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "telearm/link/legacy_thesis_link.hpp"
#include "telearm/station/robot_backend.hpp"

namespace telearm::station {

class LegacyBackend final : public RobotBackend {
 public:
  explicit LegacyBackend(std::string device, link::LegacyOptions options = {});
  ~LegacyBackend() override;  // waits for a packet in flight (bounded by its confirmation wait)
  LegacyBackend(const LegacyBackend&) = delete;
  LegacyBackend& operator=(const LegacyBackend&) = delete;

  [[nodiscard]] std::string describe() const override;
  [[nodiscard]] BackendCapabilities capabilities() const override { return {false, false, true}; }
  /// Opens the port (9600 8N1), then waits out the controller's own boot (blink code, sweep to
  /// 0°: LegacyOptions::boot_allowance), bounded by `timeout`. There is no handshake to fail.
  void connect(std::chrono::milliseconds timeout) override;
  void send_pulses(std::span<const double, kBackendChannels> pulses_us) noexcept override;
  BackendResult arm() override;
  BackendResult disarm() override;
  BackendResult estop() override;  // host side: stops sending, latched until reset()
  BackendResult reset() override;
  [[nodiscard]] BackendStatus status() const override;
  [[nodiscard]] std::string last_error() const override;
  [[nodiscard]] std::string firmware() const override { return {}; }  // the protocol cannot tell

  /// Servo library map (544..2400 µs over 0..180°), rounded to whole degrees, unclamped.
  static int degrees_for_pulse(double pulse_us) noexcept;
  static double pulse_for_degrees(int degrees) noexcept;

 private:
  using Clock = std::chrono::steady_clock;
  void sender_loop();
  BackendResult set_state(DeviceStatus to, const char* what);

  const std::string device_;
  const link::LegacyOptions options_;
  std::unique_ptr<link::LegacyThesisLink> link_;  // used by the sender thread only, after connect

  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::atomic<DeviceStatus> state_{DeviceStatus::disconnected};
  std::array<double, kBackendChannels> pending_us_{};
  bool has_pending_ = false;
  bool stop_ = false;
  // Assumed motion: from_us -> to_us between sweep_start and sweep_end.
  std::array<double, kBackendChannels> from_us_{}, to_us_{};
  Clock::time_point sweep_start_{}, sweep_end_{};
  Clock::time_point busy_until_{};  // no packet before this (boot allowance, then each sweep)
  std::uint8_t clamp_mask_ = 0;
  TargetCounters counters_;
  link::LinkStats stats_;
  std::string last_error_;

  std::thread sender_;
};

}  // namespace telearm::station
