// emulator.hpp — a chain of emulated bus servos (Feetech STS or Dynamixel X), for tests and for
// apps/telearm-bussim.
//
// Each servo holds its model's control table (control_table.hpp) and answers PING, READ,
// WRITE, REG_WRITE/ACTION, SYNC_READ, SYNC_WRITE (Dynamixel also REBOOT, BULK_READ, BULK_WRITE)
// as the protocol documents them: broadcast instructions get no status (except PING), status
// packets leave after the servo's Return_Delay_Time, one servo after the other. EEPROM rules:
// Feetech applies EEPROM writes at once but keeps them over a power cycle only while Lock is 0;
// Dynamixel refuses EEPROM writes while Torque_Enable is 1 (access error). With torque on, a
// servo moves toward its goal as a rate-limited first-order system. Fault injection (seeded):
// drop or corrupt status packets, hold them back, silence one servo, set error bits.
//
// Thread-safe: receive/take_due run on the serving thread while tests read registers.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "telearm/bus/control_table.hpp"
#include "telearm/bus/dynamixel.hpp"
#include "telearm/bus/feetech.hpp"

namespace telearm::bus {

struct EmulatorOptions {
  Protocol protocol = Protocol::feetech;
  std::string model = "sts3215";
  std::vector<std::uint8_t> ids{1, 2, 3, 4, 5, 6};
  double drop_probability = 0.0;     // a status packet is not sent
  double corrupt_probability = 0.0;  // one bit of a status packet is flipped
  int late_ms = 0;                   // every status packet leaves this much later
  std::optional<std::uint8_t> silent_id;             // this servo never answers
  std::map<std::uint8_t, std::uint8_t> error_bits;   // id -> bits OR-ed into its error byte
  std::uint64_t seed = 1;
  double time_constant_s = 0.05;  // first-order approach to the goal
  double initial_position_ticks = 2048.0;
};

// One servo: its memory (control table image) and its horn.
class EmulatedServo {
 public:
  EmulatedServo(const ModelInfo& model, std::uint8_t id, double position_ticks);

  [[nodiscard]] std::uint8_t id() const;
  // Dynamixel error number (0 = applied). Feetech servos skip what they cannot take and return 0.
  std::uint8_t write(std::uint16_t address, std::span<const std::uint8_t> data);
  std::uint8_t read(std::uint16_t address, std::uint16_t size, std::vector<std::uint8_t>& out) const;
  void step(double dt_s, double time_constant_s);
  void power_cycle();  // RAM to initial values, EEPROM to what was kept
  void reboot() { power_cycle(); }

  [[nodiscard]] std::int64_t get(std::string_view name) const;
  void poke(std::string_view name, std::int64_t value);  // bypasses access rules (tests)
  void set_position(double ticks);
  [[nodiscard]] double position_ticks() const { return actual_ticks_; }
  [[nodiscard]] const ModelInfo& model() const { return model_; }

  // REG_WRITE storage.
  std::optional<std::pair<std::uint16_t, std::vector<std::uint8_t>>> registered;

 private:
  void store(const Register& r, std::int64_t value);
  void refresh_feedback(double velocity_ticks_per_s);
  [[nodiscard]] std::int64_t offset() const;

  const ModelInfo& model_;
  std::vector<std::uint8_t> memory_;
  std::vector<std::uint8_t> kept_eeprom_;  // survives power_cycle (Feetech: written with Lock 0)
  double actual_ticks_;
  double realtime_ms_ = 0.0;
};

class BusEmulator {
 public:
  using Clock = std::chrono::steady_clock;
  struct Stats {
    std::uint64_t instructions = 0;
    std::uint64_t bad_instructions = 0;  // failed checksum/CRC
    std::uint64_t replies = 0;
    std::uint64_t dropped = 0;
    std::uint64_t corrupted = 0;
    std::uint64_t silenced = 0;
  };

  explicit BusEmulator(EmulatorOptions options);

  // Bytes from the host; the replies they cause are queued with the time they are due.
  void receive(std::span<const std::uint8_t> bytes, Clock::time_point now);
  // Advances the servos to `now` and hands out every reply due by then, in order.
  std::vector<std::uint8_t> take_due(Clock::time_point now);
  [[nodiscard]] std::optional<Clock::time_point> next_due() const;

  // Test access (locked). Throws std::invalid_argument for an unknown id or register.
  [[nodiscard]] std::int64_t get(std::uint8_t id, std::string_view name) const;
  void poke(std::uint8_t id, std::string_view name, std::int64_t value);
  void set_position(std::uint8_t id, double ticks);
  // The horn turned by hand until Present_Position reads `present_ticks` (the register's frame,
  // through the servo's Homing_Offset): a leader arm's servos are moved this way. Only while the
  // servo's torque is off; with torque on the emulator's own position model holds the horn, so
  // this throws std::invalid_argument saying so (as it does for ticks outside the register's
  // reading range: Feetech 0..4095, Dynamixel its 4-byte range).
  void set_present_position(std::uint8_t id, std::int64_t present_ticks);
  void power_cycle();
  // Replaces the fault injection (drop, corrupt, late, silent servo, error bits) while serving,
  // for tests that break a working bus; every other field of `faults` is ignored.
  void set_faults(const EmulatorOptions& faults);
  [[nodiscard]] Stats stats() const;
  [[nodiscard]] const EmulatorOptions& options() const { return options_; }
  [[nodiscard]] const ModelInfo& model() const { return model_; }

 private:
  struct Reply {
    Clock::time_point due;
    std::vector<std::uint8_t> bytes;
  };
  EmulatedServo* find(std::uint8_t id);
  const EmulatedServo& require(std::uint8_t id) const;
  void advance(Clock::time_point now);
  void reply(EmulatedServo& servo, std::uint8_t error, std::span<const std::uint8_t> data, Clock::time_point now);
  void handle_feetech(const feetech::Packet& p, Clock::time_point now);
  void handle_dynamixel(const dynamixel::Packet& p, Clock::time_point now);

  EmulatorOptions options_;
  const ModelInfo& model_;
  mutable std::mutex mutex_;
  std::vector<EmulatedServo> servos_;
  feetech::PacketParser feetech_parser_{feetech::PacketParser::Mode::instruction};
  dynamixel::PacketParser dynamixel_parser_{dynamixel::PacketParser::Mode::instruction};
  std::vector<Reply> queue_;
  Clock::time_point bus_free_;  // when the last queued reply has left
  std::optional<Clock::time_point> last_step_;
  std::mt19937_64 rng_;
  Stats stats_;
};

// Serves a BusEmulator on a file descriptor (a pty master or a socket) from its own thread.
// Does not own the descriptor.
class EmulatorServer {
 public:
  EmulatorServer(BusEmulator& emulator, int fd);
  ~EmulatorServer();
  EmulatorServer(const EmulatorServer&) = delete;
  EmulatorServer& operator=(const EmulatorServer&) = delete;
  void stop();

  // The loop itself, for a caller that wants it on its own thread (the app's main); returns
  // when `stop` becomes true or the descriptor fails.
  static void serve(BusEmulator& emulator, int fd, const std::atomic<bool>& stop);

 private:
  BusEmulator& emulator_;
  int fd_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace telearm::bus
