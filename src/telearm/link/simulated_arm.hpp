// simulated_arm.hpp — starts a simulated arm as a child process: `telearm-avrsim` (the real
// firmware ELF in simavr, `--robot avrsim`) or `telearm-bussim` (emulated bus servos, `--robot
// bussim`). Both follow one convention: the first stdout line is a JSON ready event with the pty
// path, they exit when stdin closes (--exit-on-stdin-eof) and take command lines on stdin. This
// reads the pty, keeps draining stdout (optionally into a log file), sends commands, and stops
// the child when destroyed.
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

/// Any simulator that follows the convention above: the program and its arguments.
struct SimulatorProcessOptions {
  std::string exe;                // its file name names it in messages ("telearm-bussim (pid 12) exited ...")
  std::vector<std::string> args;  // after the program; --exit-on-stdin-eof is the caller's to pass
  std::string log_path;           // when set, every stdout line is appended here
  std::chrono::milliseconds ready_timeout{10000};
};

/// telearm-avrsim's options (turned into SimulatorProcessOptions by the constructor).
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
  explicit SimulatedArm(const SimulatedArmOptions& options);  // telearm-avrsim
  explicit SimulatedArm(const SimulatorProcessOptions& options);
  ~SimulatedArm();  // SIGTERM, then SIGKILL after 2 s
  SimulatedArm(const SimulatedArm&) = delete;
  SimulatedArm& operator=(const SimulatedArm&) = delete;

  [[nodiscard]] const std::string& pty() const { return pty_; }
  [[nodiscard]] pid_t pid() const { return pid_; }

  // Empty while the child runs; once it has exited (reaped here, waitpid WNOHANG) the reason,
  // e.g. "telearm-avrsim (pid 1234) exited (signal 9)". Thread-safe.
  [[nodiscard]] std::optional<std::string> exited() const;

  // One command line to the simulator's stdin (a newline is added), e.g. telearm-bussim's
  // "silent-id 3". Throws std::runtime_error when it is not delivered (the child is gone: stdin
  // is a socket, so that is an error here and never a SIGPIPE). Thread-safe.
  void command(const std::string& line);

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
  std::string name_;  // the program's file name, for messages
  std::mutex stdin_mu_;
  std::atomic<bool> stop_{false};
  std::thread drainer_;
};

// Opens the arm's pty for a Session, at `baud` (ignored by a pty). Throws TransportError —
// "telearm-avrsim (pid N) exited (signal 9); its pty /dev/pts/M is not reopened (it may belong to
// another program now): restart the station" — once the child has exited (checked before and
// after the open, so a pty that changed hands in between is closed again unused), or when the
// SimulatedArm is gone. Holds only a weak reference.
TransportFactory simulated_arm_factory(const std::shared_ptr<SimulatedArm>& arm, unsigned baud);

// Locates telearm-avrsim, telearm-bussim and the firmware ELF for a program at `self_exe`: the
// environment (TELEARM_AVRSIM, TELEARM_BUSSIM, TELEARM_FIRMWARE_ELF) first, then the build-tree
// layout next to the program, then this build tree's own paths (compiled into telearm_link).
// Empty when nothing exists.
std::string find_avrsim_exe(const std::string& self_exe);
std::string find_bussim_exe(const std::string& self_exe);
std::string find_firmware_elf(const std::string& self_exe);

}  // namespace telearm::link
