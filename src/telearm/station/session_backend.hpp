// session_backend.hpp — a RobotBackend over a protocol v1 link::Session: `sim`, `avrsim` and
// `serial:DEV` differ only in what carries the bytes (SessionDevice), never in behaviour.
//
// Threads: the Session's own I/O thread (handshake, retransmission, heartbeats, reconnection)
// and one sender thread here, which forwards the latest pulses from send_pulses() with
// submit_targets (one SET_TARGETS in flight at a time: a slow link skips intermediate targets
// instead of queueing them) and refreshes the status snapshot that status() copies; status()
// also reads the session's link state (lock-free) itself, so a lost link shows at once even
// while the sender is busy. Commands (arm, estop, ...) go straight to the Session from the
// caller's thread, so an ESTOP never waits behind a target, and no lock is held across a device
// round trip: estop() from one thread is written at once while another waits inside arm().
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "telearm/link/session.hpp"
#include "telearm/station/robot_backend.hpp"

namespace telearm::station {

/// What a SessionBackend talks to, created by connect().
struct SessionDevice {
  std::shared_ptr<void> keep_alive;  // the simulator behind the link (child process, thread); outlives the session
  link::TransportFactory open;       // called by the Session for every (re)connection
  std::string description;           // for describe(): "avrsim /dev/pts/7 (telearm_fw.elf)"
  int pid = -1;                      // the simulator child process (avrsim), -1 when there is none
};
/// Starts or locates the device; throws (any std::exception) with the reason.
using SessionDeviceOpener = std::function<SessionDevice(std::chrono::milliseconds timeout)>;

class SessionBackend final : public RobotBackend, private BackendTestHooks {
 public:
  /// `description` is what describe() says before connect(); nothing is opened until connect().
  SessionBackend(std::string description, SessionDeviceOpener opener, link::SessionOptions options = {});
  ~SessionBackend() override;  // stops the sender, then the session (which does not disarm), then the device
  SessionBackend(const SessionBackend&) = delete;
  SessionBackend& operator=(const SessionBackend&) = delete;

  [[nodiscard]] std::string describe() const override;
  [[nodiscard]] BackendCapabilities capabilities() const override { return {}; }
  void connect(std::chrono::milliseconds timeout) override;
  void send_pulses(std::span<const double, kBackendChannels> pulses_us) noexcept override;
  BackendResult arm() override;
  BackendResult disarm() override;
  BackendResult estop() override;
  BackendResult reset() override;
  [[nodiscard]] BackendStatus status() const override;
  [[nodiscard]] std::string last_error() const override;
  [[nodiscard]] std::string firmware() const override;
  BackendTestHooks* test_hooks() noexcept override { return this; }

  /// The simulator child behind the link (avrsim; from SessionDevice::pid), -1 when there is
  /// none or before connect(). For tests and diagnostics.
  [[nodiscard]] int device_pid() const { return device_pid_.load(); }

 private:
  void drop_link() override;
  void stall_link(bool stalled) override;

  BackendResult run_command(link::proto::MsgType type, const char* what);
  void sender_loop();
  void refresh_status();  // rebuilds snapshot_ from the session (allocates: sender/command threads only)

  const std::string initial_description_;
  const SessionDeviceOpener opener_;
  const link::SessionOptions options_;

  // Set once by connect() before the sender starts; read-only afterwards. Declaration order is
  // destruction order reversed: the device outlives the session, which outlives the sender.
  SessionDevice device_;
  std::shared_ptr<std::atomic<bool>> stalled_ = std::make_shared<std::atomic<bool>>(false);
  std::unique_ptr<link::Session> session_;
  std::atomic<const link::Session*> live_session_{nullptr};  // session_ for status(), which may race connect()
  std::atomic<int> device_pid_{-1};
  std::string firmware_;

  // Latest-value mailbox between the control thread and the sender.
  std::mutex pending_mu_;
  std::condition_variable pending_cv_;
  std::array<std::uint16_t, kBackendChannels> pending_us_{};
  bool has_pending_ = false;
  bool stop_ = false;

  // Read lock-free by send_pulses: the device is armed as far as this host knows.
  std::atomic<bool> armed_{false};
  TargetCounters counters_;
  std::atomic<std::uint8_t> clamp_mask_{0};
  std::array<std::uint16_t, kBackendChannels> acked_us_{};  // guarded by status_mu_
  std::chrono::steady_clock::time_point acked_at_{};      // guarded by status_mu_

  // Orders armed_ updates between refresh_status and commands. Held only for a few plain
  // operations, never across a session call, so estop() never waits for another command.
  std::mutex refresh_mu_;
  int disarming_ = 0;               // commands between clearing armed_ and the session having seen them
  std::uint64_t disarm_epoch_ = 0;  // +1 when such a command starts and when it has been submitted
  mutable std::mutex status_mu_;
  BackendStatus snapshot_;
  std::string connect_error_;

  std::thread sender_;
};

}  // namespace telearm::station
