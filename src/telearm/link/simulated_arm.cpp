// simulated_arm.cpp — fork/exec of a simulator (telearm-avrsim, telearm-bussim), its ready line,
// stdout draining, stdin commands, shutdown.
#include "telearm/link/simulated_arm.hpp"

#include "telearm/link/serial_transport.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace telearm::link {
namespace {

namespace fs = std::filesystem;

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The "pty" member of {"event":"ready","pty":"/dev/pts/N",...}; a full JSON parser is not needed
// for one string field that the simulator always writes the same way.
std::string pty_from_ready(const std::string& line) {
  if (line.find("\"event\":\"ready\"") == std::string::npos) return {};
  const std::string key = "\"pty\":\"";
  const auto at = line.find(key);
  if (at == std::string::npos) return {};
  const auto end = line.find('"', at + key.size());
  return end == std::string::npos ? std::string() : line.substr(at + key.size(), end - at - key.size());
}

std::string first_existing(const std::vector<fs::path>& candidates) {
  for (const auto& p : candidates) {
    std::error_code ec;
    if (!p.empty() && fs::is_regular_file(p, ec)) return fs::weakly_canonical(p, ec).string();
  }
  return {};
}

}  // namespace

namespace {

SimulatorProcessOptions avrsim_process(const SimulatedArmOptions& o) {
  if (o.avrsim_exe.empty()) throw std::runtime_error("telearm-avrsim not found; build it or set TELEARM_AVRSIM");
  SimulatorProcessOptions p;
  p.exe = o.avrsim_exe;
  p.args = {"--speed", std::to_string(o.speed), "--report-hz", std::to_string(o.report_hz), "--exit-on-stdin-eof"};
  if (!o.firmware_elf.empty()) {
    p.args.push_back("--elf");
    p.args.push_back(o.firmware_elf);
  }
  p.args.insert(p.args.end(), o.extra_args.begin(), o.extra_args.end());
  p.log_path = o.log_path;
  p.ready_timeout = o.ready_timeout;
  return p;
}

}  // namespace

SimulatedArm::SimulatedArm(const SimulatedArmOptions& o) : SimulatedArm(avrsim_process(o)) {}

SimulatedArm::SimulatedArm(const SimulatorProcessOptions& o) : log_path_(o.log_path), name_(fs::path(o.exe).filename().string()) {
  if (o.exe.empty()) throw std::runtime_error("simulator program not given");
  // stdin is a socket, not a pipe: a command written after the child died fails with EPIPE
  // (MSG_NOSIGNAL) instead of killing this process with SIGPIPE.
  int in_pair[2], out_pipe[2];
  if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, in_pair) != 0 || pipe2(out_pipe, O_CLOEXEC) != 0)
    throw std::runtime_error(std::string("pipe: ") + std::strerror(errno));
  char tmpl[] = "/tmp/telearm-sim-stderr-XXXXXX";
  const int err_fd = mkstemp(tmpl);
  if (err_fd < 0) throw std::runtime_error(std::string("mkstemp: ") + std::strerror(errno));
  stderr_path_ = tmpl;

  std::vector<std::string> args{o.exe};
  args.insert(args.end(), o.args.begin(), o.args.end());
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);

  pid_ = fork();
  if (pid_ < 0) throw std::runtime_error(std::string("fork: ") + std::strerror(errno));
  if (pid_ == 0) {
    dup2(in_pair[1], STDIN_FILENO);
    dup2(out_pipe[1], STDOUT_FILENO);
    dup2(err_fd, STDERR_FILENO);
    execv(argv[0], argv.data());
    _exit(127);
  }
  close(in_pair[1]);
  close(out_pipe[1]);
  close(err_fd);
  // stdin stays open: the simulator exits on its EOF, so it dies with us even on a crash.
  stdin_fd_ = in_pair[0];
  stdout_fd_ = out_pipe[0];

  const auto deadline = std::chrono::steady_clock::now() + o.ready_timeout;
  std::string buf;
  while (pty_.empty()) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    pollfd pfd{stdout_fd_, POLLIN, 0};
    if (left.count() <= 0 || poll(&pfd, 1, static_cast<int>(left.count())) <= 0) break;
    char chunk[4096];
    const ssize_t n = read(stdout_fd_, chunk, sizeof chunk);
    if (n <= 0) break;
    buf.append(chunk, static_cast<std::size_t>(n));
    const auto nl = buf.find('\n');
    if (nl != std::string::npos) {
      pty_ = pty_from_ready(buf.substr(0, nl));
      pending_ = buf.substr(nl + 1);
      if (!log_path_.empty()) std::ofstream(log_path_, std::ios::app) << buf.substr(0, nl + 1);
      if (pty_.empty()) break;
    }
  }
  if (pty_.empty()) {
    const std::string err = read_file(stderr_path_);
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    pid_ = -1;
    close(stdin_fd_);
    close(stdout_fd_);
    unlink(stderr_path_.c_str());
    throw std::runtime_error(name_ + " (" + o.exe + ") did not report a pty" +
                             (err.empty() ? std::string() : ": " + err));
  }
  drainer_ = std::thread([this] { drain(); });
}

void SimulatedArm::drain() {
  std::ofstream log;
  if (!log_path_.empty()) log.open(log_path_, std::ios::app);
  if (log && !pending_.empty()) log << pending_ << std::flush;
  while (!stop_) {
    pollfd pfd{stdout_fd_, POLLIN, 0};
    if (poll(&pfd, 1, 50) <= 0) continue;
    char chunk[4096];
    const ssize_t n = read(stdout_fd_, chunk, sizeof chunk);
    if (n <= 0) break;
    if (log) log.write(chunk, n).flush();
  }
}

std::optional<std::string> SimulatedArm::reap_locked(bool wait) const {
  if (exit_reason_ || pid_ <= 0) return exit_reason_;
  int status = 0;
  const pid_t r = waitpid(pid_, &status, wait ? 0 : WNOHANG);
  if (r == 0) return std::nullopt;  // still running
  std::string how;
  if (r < 0) how = std::string("cannot be waited for: ") + std::strerror(errno);
  else if (WIFSIGNALED(status)) how = "exited (signal " + std::to_string(WTERMSIG(status)) + ")";
  else if (WIFEXITED(status)) how = "exited (status " + std::to_string(WEXITSTATUS(status)) + ")";
  else how = "exited";
  exit_reason_ = name_ + " (pid " + std::to_string(pid_) + ") " + how;
  return exit_reason_;
}

std::optional<std::string> SimulatedArm::exited() const {
  std::lock_guard lock(status_mu_);
  return reap_locked(false);
}

void SimulatedArm::command(const std::string& line) {
  const std::string text = line + "\n";
  std::lock_guard lock(stdin_mu_);
  for (std::size_t done = 0; done < text.size();) {
    const ssize_t n = ::send(stdin_fd_, text.data() + done, text.size() - done, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw std::runtime_error(name_ + ": command '" + line + "' not delivered: " + std::strerror(errno));
    done += static_cast<std::size_t>(n);
  }
}

SimulatedArm::~SimulatedArm() {
  {
    // Only a child not yet reaped is signalled: a reaped pid may already be someone else's.
    std::lock_guard lock(status_mu_);
    if (pid_ > 0 && !reap_locked(false)) {
      kill(pid_, SIGTERM);
      for (int i = 0; i < 200 && !reap_locked(false); ++i) usleep(10000);
      if (!exit_reason_) {
        kill(pid_, SIGKILL);
        reap_locked(true);
      }
    }
  }
  stop_ = true;
  if (drainer_.joinable()) drainer_.join();
  if (stdin_fd_ >= 0) close(stdin_fd_);
  if (stdout_fd_ >= 0) close(stdout_fd_);
  if (!stderr_path_.empty()) unlink(stderr_path_.c_str());
}

TransportFactory simulated_arm_factory(const std::shared_ptr<SimulatedArm>& arm, unsigned baud) {
  return [weak = std::weak_ptr<SimulatedArm>(arm), baud]() -> std::unique_ptr<Transport> {
    const auto sim = weak.lock();
    if (!sim) throw TransportError("simulated arm stopped; restart the station");
    auto refuse = [&](const std::string& why) {
      return TransportError(why + "; its pty " + sim->pty() +
                            " is not reopened (it may belong to another program now): restart the station");
    };
    if (auto why = sim->exited()) throw refuse(*why);
    auto t = std::make_unique<SerialTransport>(sim->pty(), baud);
    // Alive before and after the open: it holds its master for life and an unreaped pid is not
    // reused, so the pty we opened is its own. (The kernel closes a dying process's files just
    // before it becomes reapable; another program would have to get the freed pty number inside
    // that instant, and we to open it then, for this to miss.)
    if (auto why = sim->exited()) {
      t->close();
      throw refuse(*why);
    }
    return t;
  };
}

std::string find_avrsim_exe(const std::string& self_exe) {
  if (const char* env = std::getenv("TELEARM_AVRSIM")) return env;
  const fs::path dir = fs::path(self_exe).parent_path();
  return first_existing({dir / "telearm-avrsim", dir / ".." / "telearm-avrsim" / "telearm-avrsim", TELEARM_AVRSIM_EXE_DEFAULT});
}

std::string find_bussim_exe(const std::string& self_exe) {
  if (const char* env = std::getenv("TELEARM_BUSSIM"); env && *env) return env;
  const fs::path dir = fs::path(self_exe).parent_path();
  return first_existing({dir / "telearm-bussim", dir / ".." / "telearm-bussim" / "telearm-bussim", TELEARM_BUSSIM_EXE_DEFAULT});
}

std::string find_firmware_elf(const std::string& self_exe) {
  if (const char* env = std::getenv("TELEARM_FIRMWARE_ELF")) return env;
  const fs::path dir = fs::path(self_exe).parent_path();
  return first_existing({dir / "telearm_fw.elf", dir / ".." / ".." / "firmware" / "telearm_fw.elf", TELEARM_FIRMWARE_ELF_DEFAULT});
}

}  // namespace telearm::link
