// simulated_arm.hpp — starts `telearm-avrsim` (the real firmware ELF in simavr) as a child
// process for `--robot avrsim`, reads the pty path from its first JSON line, keeps draining its
// stdout (optionally into a log file), and stops it when destroyed.
//
// A pty number is reused by the kernel as soon as its master closes: once the simulator died,
// its /dev/pts/N may belong to another program (another simulator) moments later. So the link
// to a simulated arm is opened only through simulated_arm_factory, which refuses for good once
// the child has exited, rather than by path.
#pragma once

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "telearm/link/transport.hpp"

namespace telearm::link {

struct SimulatedArmOptions {
  std::string avrsim_exe;     // path of telearm-avrsim
  std::string firmware_elf;   // empty: the simulator's own default (the built firmware)
  double speed = 1.0;         // simulated seconds per wall second; 0 = as fast as possible
  double report_hz = 0;       // "pulses" lines per simulated second; 0 = none
  std::string log_path;       // when set, every stdout line of the simulator is appended here
  std::vector<std::string> extra_args;
  std::chrono::milliseconds ready_timeout{10000};
};

class SimulatedArm {
 public:
  // Throws std::runtime_error with the simulator's stderr when it does not become ready.
  explicit SimulatedArm(const SimulatedArmOptions& options);
  ~SimulatedArm();  // SIGTERM, then SIGKILL after 2 s
  SimulatedArm(const SimulatedArm&) = delete;
  SimulatedArm& operator=(const SimulatedArm&) = delete;

  [[nodiscard]] const std::string& pty() const { return pty_; }
  [[nodiscard]] pid_t pid() const { return pid_; }

  // Empty while the child runs; once it has exited (reaped here, waitpid WNOHANG) the reason,
  // e.g. "telearm-avrsim (pid 1234) exited (signal 9)". Thread-safe.
  [[nodiscard]] std::optional<std::string> exited() const;

 private:
  void drain();
  std::optional<std::string> reap_locked(bool wait) const;  // status_mu_ held
  pid_t pid_ = -1;
  mutable std::mutex status_mu_;
  mutable std::optional<std::string> exit_reason_;  // set once the child is reaped (pid no longer ours)
  int stdout_fd_ = -1;
  int stdin_fd_ = -1;
  std::string stderr_path_;
  std::string pty_;
  std::string log_path_;
  std::string pending_;
  std::atomic<bool> stop_{false};
  std::thread drainer_;
};

// Opens the arm's pty for a Session, at `baud` (ignored by a pty). Throws TransportError —
// "telearm-avrsim (pid N) exited (signal 9); its pty /dev/pts/M is not reopened (it may belong to
// another program now): restart the station" — once the child has exited (checked before and
// after the open, so a pty that changed hands in between is closed again unused), or when the
// SimulatedArm is gone. Holds only a weak reference.
TransportFactory simulated_arm_factory(const std::shared_ptr<SimulatedArm>& arm, unsigned baud);

// Locates telearm-avrsim and the firmware ELF for a program at `self_exe`: the environment
// (TELEARM_AVRSIM, TELEARM_FIRMWARE_ELF) first, then the build-tree layout next to the program,
// then this build tree's own paths (compiled into telearm_link). Empty when nothing exists.
std::string find_avrsim_exe(const std::string& self_exe);
std::string find_firmware_elf(const std::string& self_exe);

}  // namespace telearm::link
