// avrsim_process.hpp — runs telearm-avrsim as a real subprocess for integration tests.
//
// Starts the executable with pipes on stdin/stdout (stderr to a temporary file, read at the
// end), reads its JSON lines with timeouts, and opens the pty it announces, so tests drive the
// simulator exactly the way a host program would. Reusable by any suite that needs the simulated
// arm (link session, CLI, benchmarks).
#pragma once

#include <sys/types.h>

#include <chrono>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace telearm::test {

class AvrsimProcess {
 public:
  // Starts `exe args...`; does not wait for anything.
  AvrsimProcess(const std::string& exe, const std::vector<std::string>& args);
  ~AvrsimProcess();  // SIGKILLs and reaps the child if it is still running
  AvrsimProcess(const AvrsimProcess&) = delete;
  AvrsimProcess& operator=(const AvrsimProcess&) = delete;

  // Next complete stdout line parsed as JSON; empty on timeout or EOF.
  std::optional<nlohmann::json> next_json(std::chrono::milliseconds timeout);
  // Next line whose "event" equals `event`, skipping others.
  std::optional<nlohmann::json> next_event(const std::string& event, std::chrono::milliseconds timeout);

  void close_stdin();
  void send_signal(int sig);
  // Exit status (WEXITSTATUS, or 128 + signal); empty if still running after the timeout.
  std::optional<int> wait_exit(std::chrono::milliseconds timeout);
  // Everything the child wrote to stderr so far.
  [[nodiscard]] std::string stderr_text() const;
  [[nodiscard]] pid_t pid() const { return pid_; }

 private:
  bool read_line(std::string& line, std::chrono::milliseconds timeout);
  pid_t pid_ = -1;
  int stdin_fd_ = -1;
  int stdout_fd_ = -1;
  std::string stderr_path_;
  std::string buffer_;
  std::optional<int> exit_status_;
};

// A host-side open of the simulator's pty (raw, non-blocking reads with a deadline).
class PtyClient {
 public:
  explicit PtyClient(const std::string& path);  // throws std::runtime_error
  ~PtyClient();
  PtyClient(const PtyClient&) = delete;
  PtyClient& operator=(const PtyClient&) = delete;

  // Blocks until all bytes are written; throws if the simulator takes none for 10 s.
  void write_all(const std::vector<unsigned char>& bytes);
  // Reads until `count` bytes arrived or the timeout passed.
  std::vector<unsigned char> read_exactly(std::size_t count, std::chrono::milliseconds timeout);
  // Reads whatever arrives until nothing has come for `quiet`, or `timeout` passed.
  std::vector<unsigned char> read_until_quiet(std::chrono::milliseconds quiet, std::chrono::milliseconds timeout);

 private:
  int fd_ = -1;
};

}  // namespace telearm::test
