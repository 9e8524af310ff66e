// `telearm run` as a real subprocess for the security and fault suite: the station with the
// real firmware in simavr (its child, telearm-avrsim), on a free loopback port, with its data in
// a private folder. The suite talks to it as any client would (WebSocket, raw TCP) and acts on
// its processes as a failing device would (SIGSTOP, SIGKILL of the simulator).
#pragma once

#include <utility>  // before Boost.Asio (its awaitable.hpp uses std::exchange)

#include "ws_test_client.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace telearm::testing {

struct RunOptions {
  std::vector<std::string> extra_args;  // after `run --robot avrsim --port 0 ...`
  std::string db;                       // recording database (empty: one in the private folder)
  std::string prefix;                   // e.g. "prlimit --nofile=96:96" (run through /bin/sh)
};

class RunningStation {
 public:
  explicit RunningStation(const RunOptions& o = {}) {
    static int counter = 0;
    dir_ = std::filesystem::temp_directory_path() / ("telearm_security_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    std::filesystem::create_directories(dir_);
    db_ = o.db.empty() ? (dir_ / "recordings.sqlite").string() : o.db;
    std::string cmd = "exec ";
    if (!o.prefix.empty()) cmd += o.prefix + " ";
    cmd += std::string(TELEARM_CLI) + " run --robot avrsim --port 0 --calibration builtin --db " + db_ + " --web-dir " + (dir_ / "noweb").string();
    for (const auto& a : o.extra_args) cmd += " " + a;
    int out[2];
    if (pipe(out) != 0) throw std::runtime_error("pipe failed");
    pid_ = fork();
    if (pid_ == 0) {
      dup2(out[1], STDOUT_FILENO);
      const int err = ::open((dir_ / "stderr.txt").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
      if (err >= 0) dup2(err, STDERR_FILENO);
      close(out[0]);
      setenv("XDG_DATA_HOME", dir_.c_str(), 1);  // never the developer's calibration or recordings
      execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    close(out[1]);
    out_fd_ = out[0];
    const std::string first = read_line(std::chrono::seconds(30));
    // http://127.0.0.1:PORT/?token=TOKEN
    const auto colon = first.rfind(':');
    const auto slash = first.find('/', colon);
    const auto eq = first.find("token=");
    if (colon == std::string::npos || slash == std::string::npos || eq == std::string::npos)
      throw std::runtime_error("telearm run did not print its link; stderr: " + stderr_text());
    port_ = static_cast<unsigned short>(std::stoi(first.substr(colon + 1, slash - colon - 1)));
    token_ = first.substr(eq + 6);
    drain_ = std::thread([this] {
      char buf[4096];
      while (::read(out_fd_, buf, sizeof buf) > 0) {
      }
    });
  }

  ~RunningStation() {
    if (pid_ > 0) {
      if (sim_stopped_) kill_simulator(SIGCONT);
      ::kill(pid_, SIGTERM);
      if (!wait_exit(std::chrono::seconds(10))) {
        ::kill(pid_, SIGKILL);
        waitpid(pid_, nullptr, 0);
      }
    }
    if (drain_.joinable()) drain_.join();
    if (out_fd_ >= 0) close(out_fd_);
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

  unsigned short port() const { return port_; }
  const std::string& token() const { return token_; }
  pid_t pid() const { return pid_; }
  const std::string& db() const { return db_; }
  const std::filesystem::path& dir() const { return dir_; }
  std::string ws_target() const { return "/ws?token=" + token_; }
  std::string stderr_text() const {
    std::ifstream in(dir_ / "stderr.txt");
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }

  /// A connected WebSocket client with its welcome taken.
  std::unique_ptr<WsClient> client(bool parse_big = false) const {
    auto c = std::make_unique<WsClient>();
    c->parse_big = parse_big;
    if (c->connect(port_, ws_target()) != 101) throw std::runtime_error("WebSocket upgrade refused");
    if (!c->wait_type("welcome", std::chrono::seconds(5))) throw std::runtime_error("no welcome");
    return c;
  }

  /// The station process's telearm-avrsim child (0 if none).
  pid_t simulator_pid() const {
    for (pid_t p : children_of(pid_)) {
      std::ifstream comm("/proc/" + std::to_string(p) + "/comm");
      std::string name;
      comm >> name;
      if (name.rfind("telearm-avrsim", 0) == 0) return p;
    }
    return 0;
  }
  void kill_simulator(int sig) {
    const pid_t p = simulator_pid();
    if (p <= 0) throw std::runtime_error("no telearm-avrsim child");
    ::kill(p, sig);
    if (sig == SIGSTOP) sim_stopped_ = true;
    if (sig == SIGCONT || sig == SIGKILL) sim_stopped_ = false;
  }

  /// CPU time (user + system) the station process has used, in seconds.
  double cpu_seconds() const {
    std::ifstream in("/proc/" + std::to_string(pid_) + "/stat");
    std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const auto close_paren = s.rfind(')');
    std::istringstream rest(s.substr(close_paren + 2));
    std::string field;
    std::vector<std::string> f;
    while (rest >> field) f.push_back(field);
    // After ')': state(0) ppid ... utime is field 14 of the whole line, i.e. index 11 here.
    const double ticks = static_cast<double>(sysconf(_SC_CLK_TCK));
    return (std::stod(f.at(11)) + std::stod(f.at(12))) / ticks;
  }

  bool alive() const { return pid_ > 0 && waitpid(pid_, nullptr, WNOHANG) == 0; }

 private:
  static std::vector<pid_t> children_of(pid_t parent) {
    std::vector<pid_t> out;
    DIR* d = opendir("/proc");
    if (!d) return out;
    while (dirent* e = readdir(d)) {
      const pid_t p = static_cast<pid_t>(std::atoi(e->d_name));
      if (p <= 0) continue;
      std::ifstream in(std::string("/proc/") + e->d_name + "/stat");
      std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      const auto close_paren = s.rfind(')');
      if (close_paren == std::string::npos) continue;
      std::istringstream rest(s.substr(close_paren + 2));
      std::string state;
      pid_t ppid = 0;
      rest >> state >> ppid;
      if (ppid == parent) out.push_back(p);
    }
    closedir(d);
    return out;
  }

  std::string read_line(std::chrono::milliseconds timeout) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    std::string line;
    char c = 0;
    while (std::chrono::steady_clock::now() < until) {
      pollfd p{out_fd_, POLLIN, 0};
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - std::chrono::steady_clock::now());
      if (poll(&p, 1, static_cast<int>(std::max<long>(1, left.count()))) <= 0) continue;
      if (::read(out_fd_, &c, 1) != 1) break;
      if (c == '\n') return line;
      line.push_back(c);
    }
    return line;
  }

  bool wait_exit(std::chrono::milliseconds timeout) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < until) {
      if (waitpid(pid_, nullptr, WNOHANG) == pid_) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return false;
  }

  std::filesystem::path dir_;
  std::string db_;
  pid_t pid_ = -1;
  int out_fd_ = -1;
  unsigned short port_ = 0;
  std::string token_;
  std::thread drain_;
  bool sim_stopped_ = false;
};

}  // namespace telearm::testing
