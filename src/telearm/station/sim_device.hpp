// sim_device.hpp — the `sim` backend's device: the firmware's own control logic
// (telearm::fw::Controller, firmware/core) on a real-time HAL in a thread, talking protocol v1
// over one end of a socketpair. The host side is an ordinary FdTransport on the other end, so
// the SessionBackend above it cannot tell `sim` from a board: same limits, rate limit, 250 ms
// watchdog, latched e-stop, telemetry.
#pragma once

#include <memory>
#include <string>

#include "telearm/link/transport.hpp"

namespace telearm::station {

class SimDevice {
 public:
  SimDevice();   // boots the controller (EEPROM erased: default configuration) and starts its loop
  ~SimDevice();  // stops the loop
  SimDevice(const SimDevice&) = delete;
  SimDevice& operator=(const SimDevice&) = delete;

  /// A new host-side transport on the same link (every Session reconnection calls this).
  [[nodiscard]] std::unique_ptr<link::Transport> open_host();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace telearm::station
