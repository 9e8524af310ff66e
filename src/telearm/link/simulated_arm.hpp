// simulated_arm.hpp — starts `telearm-avrsim` (the real firmware ELF in simavr) as a child
// process for `--robot avrsim`, reads the pty path from its first JSON line, keeps draining its
// stdout (optionally into a log file), and stops it when destroyed.
#pragma once

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <string>
#include <thread>
#include <vector>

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

 private:
  void drain();
  pid_t pid_ = -1;
  int stdout_fd_ = -1;
  int stdin_fd_ = -1;
  std::string stderr_path_;
  std::string pty_;
  std::string log_path_;
  std::string pending_;
  std::atomic<bool> stop_{false};
  std::thread drainer_;
};

// Locates telearm-avrsim and the firmware ELF for a program at `self_exe`: the environment
// (TELEARM_AVRSIM, TELEARM_FIRMWARE_ELF) first, then the build-tree layout next to the program,
// then this build tree's own paths (compiled into telearm_link). Empty when nothing exists.
std::string find_avrsim_exe(const std::string& self_exe);
std::string find_firmware_elf(const std::string& self_exe);

}  // namespace telearm::link
