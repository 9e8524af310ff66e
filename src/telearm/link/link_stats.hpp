// link_stats.hpp — what a session knows about the health of its link: host-side counters,
// round-trip times of acknowledged frames, and the device's own counters from TELEMETRY.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace telearm::link {

struct RttStats {
  std::uint64_t samples = 0;  // first-try replies only (Karn: a retransmitted frame's RTT is ambiguous)
  double min_ms = 0, max_ms = 0, p50_ms = 0, p99_ms = 0;  // p50/p99 over the last 4096 samples
};

struct LinkStats {
  // Host side.
  std::uint64_t frames_sent = 0;       // every frame written, retransmissions included
  std::uint64_t frames_received = 0;   // CRC-valid frames from the device
  std::uint64_t retransmits = 0;
  std::uint64_t timeouts = 0;          // requests that got no reply after every try
  std::uint64_t acks = 0, nacks = 0;
  std::uint64_t heartbeats = 0;
  std::uint64_t host_crc_errors = 0;   // device -> host frames that failed their CRC
  std::uint64_t host_framing_errors = 0;  // LEN too large, truncated, junk runs
  std::uint64_t device_frames_missed = 0;  // gaps in the device's own SEQ
  std::uint64_t telemetry_frames = 0;
  std::uint64_t connects = 0;          // successful IDENTIFY handshakes (1 + reconnects)
  std::uint64_t link_losses = 0;       // transports dropped: failures, silence, and handshakes that got no reply
  RttStats rtt;
  // Device side, from the latest TELEMETRY (absent before the first one).
  bool have_device = false;
  std::uint32_t device_good_frames = 0, device_crc_errors = 0, device_framing_errors = 0,
                device_overruns = 0, device_uptime_ms = 0;
  std::uint16_t device_loop_time_max_us = 0, device_rx_age_ms = 0;
};

}  // namespace telearm::link
