// legacy_thesis_link.hpp — drives an unmodified thesis controller ("BotProtocol v0.2", docs/thesis.md
// §4) so the station can run the original arm before its firmware is replaced.
//
// Wire: 9600 8N1; host sends 0xFA + six whole-degree bytes (base, shoulder, elbow, pitch, roll,
// gripper, each 0..180); the device answers 0xFB and then sweeps there, blocking, in
// 0.9 x (euclidean distance in degrees) steps of 10 ms, reading nothing meanwhile. A packet that
// does not start with 0xFA earns one 0xFC per boot ("resend"), silence afterwards.
//
// Limits of that protocol, which no host can fix (docs/link.md):
//  - no checksum: a corrupted angle byte is obeyed; the host cannot detect it;
//  - no telemetry: the host never learns where the servos are, only that a packet was accepted;
//  - no e-stop, no disarm, no watchdog: the only way to stop is to stop sending (a sweep in
//    progress always runs to its end);
//  - at boot the device sweeps every servo to 0 degrees by itself.
// What this class adds: clamping to 0..180, pacing (never send while the device is sweeping, so
// commands never pile up in its 64-byte buffer), 0xFB confirmation with bounded resends, and the
// single 0xFC resend request.
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <memory>
#include <string>

#include "telearm/link/transport.hpp"

namespace telearm::link {

constexpr unsigned kLegacyBaud = 9600;
constexpr std::uint8_t kLegacyControl = 0xFA;    // CONTROL_CHARACTER: starts a packet
constexpr std::uint8_t kLegacyConfirmed = 0xFB;  // PACKET_CONFIRMED
constexpr std::uint8_t kLegacyResend = 0xFC;     // RESEND_PACKET (once per boot)

using ServoDegrees = std::array<int, 6>;

struct LegacyOptions {
  // The device may still be blinking its boot code and sweeping to 0 when we first talk to it.
  std::chrono::milliseconds boot_allowance{3000};
  std::chrono::milliseconds confirm_margin{500};  // wait for 0xFB beyond the expected busy time
  int max_tries = 3;
};

struct LegacyResult {
  bool confirmed = false;
  int tries = 0;
  bool resend_requested = false;  // the device sent its one 0xFC
  std::uint8_t clamped_mask = 0;  // bit i: servo i was outside 0..180 and was clamped
  ServoDegrees sent{};
  double sweep_s = 0;             // expected duration of the move the device started
  std::string message;
};

class LegacyThesisLink {
 public:
  explicit LegacyThesisLink(std::unique_ptr<Transport> transport, LegacyOptions options = {});

  // Sends one target and waits (bounded) for its 0xFB. Does not wait for the sweep to end.
  LegacyResult send_target(const ServoDegrees& degrees);
  // Blocks until the sweep the device was last told to make should be over.
  void wait_until_idle() const;

  // 0.9 x euclidean distance x 10 ms: the thesis firmware's blocking sweep time.
  static double sweep_seconds(const ServoDegrees& from, const ServoDegrees& to);

  // Where the device should be: all zeros after its boot sweep until a packet is confirmed.
  [[nodiscard]] const ServoDegrees& assumed_position() const { return position_; }

 private:
  using Clock = std::chrono::steady_clock;
  std::unique_ptr<Transport> transport_;
  LegacyOptions opt_;
  ServoDegrees position_{};  // the boot sweep ends at 0 degrees on every servo
  Clock::time_point busy_until_;
};

}  // namespace telearm::link
