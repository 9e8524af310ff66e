// link_corrupting_proxy.hpp — a pty proxy between a host Session and telearm-avrsim that corrupts
// frames with a seeded RNG: bit flips, byte bursts, drops, duplicates, truncations, splices (head
// of the previous frame + tail of this one), and junk between frames; replies from the device
// are corrupted too. It counts exactly how many intact host frames it delivered, and decodes the
// device's TELEMETRY before corrupting it, so a test can compare the device's good-frame counter
// with what was really sent intact.
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "telearm/link/protocol/protocol.hpp"

namespace telearm::test {

struct ProxyCounts {
  std::uint64_t host_frames = 0;            // frames the host wrote (retransmissions included)
  std::uint64_t host_intact_delivered = 0;  // unmodified copies written to the device (duplicates count twice)
  std::uint64_t host_corrupted = 0;         // frames the device never received intact
  std::uint64_t flips = 0, bursts = 0, drops = 0, truncations = 0, splices = 0;
  std::uint64_t duplicates = 0, junk_runs = 0;  // disturbances that leave the frame intact
  std::uint64_t device_frames = 0, device_corrupted = 0;
  std::uint64_t device_states_seen_mask = 0;  // bit s: TELEMETRY with DeviceState s was seen
  // A copy of the device's parser run over exactly the bytes sent to the device: frames it finds
  // that are not one of the intact frames are CRC-32C collisions of corrupted bytes.
  std::uint64_t shadow_frames = 0;
  std::uint64_t shadow_host_frames = 0;  // byte-identical to a frame the host sent
  std::uint64_t collisions = 0;          // anything else: corrupted bytes that passed the CRC
  std::uint64_t harmful_collisions = 0;  // collisions that decode as a command that could move
  std::string collision_log;             // type and bytes of the first few collisions
};

class CorruptingPtyProxy {
 public:
  // host_rate / device_rate: probability that a frame in that direction is disturbed.
  CorruptingPtyProxy(const std::string& device_pty, std::uint64_t seed, double host_rate, double device_rate);
  ~CorruptingPtyProxy();
  CorruptingPtyProxy(const CorruptingPtyProxy&) = delete;
  CorruptingPtyProxy& operator=(const CorruptingPtyProxy&) = delete;

  [[nodiscard]] const std::string& host_path() const { return slave_path_; }
  void set_corrupting(bool on) { corrupting_ = on; }
  [[nodiscard]] ProxyCounts counts() const;
  // The latest TELEMETRY as the device sent it (before any corruption on the way to the host).
  [[nodiscard]] std::optional<protocol::Telemetry> device_telemetry() const;

 private:
  void host_to_device();
  void device_to_host();
  void write_all(int fd, const std::vector<std::uint8_t>& bytes);

  int master_fd_ = -1, slave_keep_fd_ = -1, device_fd_ = -1;
  std::string slave_path_;
  std::atomic<bool> stop_{false};
  std::atomic<bool> corrupting_{true};
  double host_rate_, device_rate_;
  std::mt19937_64 host_rng_, device_rng_;
  mutable std::mutex mu_;
  ProxyCounts counts_;
  std::optional<protocol::Telemetry> telemetry_;
  std::thread up_, down_;
};

}  // namespace telearm::test
