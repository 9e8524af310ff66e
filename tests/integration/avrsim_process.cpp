// avrsim_process.cpp — subprocess and pty plumbing for the telearm-avrsim integration tests.
#include "avrsim_process.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <thread>

namespace telearm::test {
namespace {

using Clock = std::chrono::steady_clock;

int remaining_ms(Clock::time_point deadline) {
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
  return left > 0 ? static_cast<int>(left) : 0;
}

}  // namespace

AvrsimProcess::AvrsimProcess(const std::string& exe, const std::vector<std::string>& args) {
  int in_pipe[2];
  int out_pipe[2];
  if (pipe2(in_pipe, O_CLOEXEC) != 0 || pipe2(out_pipe, O_CLOEXEC) != 0)
    throw std::runtime_error(std::string("pipe: ") + std::strerror(errno));
  char tmpl[] = "/tmp/telearm-avrsim-stderr-XXXXXX";
  const int err_fd = mkstemp(tmpl);
  if (err_fd < 0) throw std::runtime_error(std::string("mkstemp: ") + std::strerror(errno));
  stderr_path_ = tmpl;

  std::vector<std::string> argv_store{exe};
  argv_store.insert(argv_store.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : argv_store) argv.push_back(a.data());
  argv.push_back(nullptr);

  pid_ = fork();
  if (pid_ < 0) throw std::runtime_error(std::string("fork: ") + std::strerror(errno));
  if (pid_ == 0) {
    dup2(in_pipe[0], STDIN_FILENO);
    dup2(out_pipe[1], STDOUT_FILENO);
    dup2(err_fd, STDERR_FILENO);
    execv(exe.c_str(), argv.data());
    _exit(127);
  }
  close(in_pipe[0]);
  close(out_pipe[1]);
  close(err_fd);
  stdin_fd_ = in_pipe[1];
  stdout_fd_ = out_pipe[0];
}

AvrsimProcess::~AvrsimProcess() {
  if (!exit_status_ && pid_ > 0) {
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
  }
  if (stdin_fd_ >= 0) close(stdin_fd_);
  if (stdout_fd_ >= 0) close(stdout_fd_);
  if (!stderr_path_.empty()) unlink(stderr_path_.c_str());
}

bool AvrsimProcess::read_line(std::string& line, std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    const auto nl = buffer_.find('\n');
    if (nl != std::string::npos) {
      line = buffer_.substr(0, nl);
      buffer_.erase(0, nl + 1);
      return true;
    }
    pollfd pfd{stdout_fd_, POLLIN, 0};
    const int n = poll(&pfd, 1, remaining_ms(deadline));
    if (n <= 0) return false;
    char chunk[4096];
    const ssize_t got = read(stdout_fd_, chunk, sizeof chunk);
    if (got <= 0) return false;  // EOF: the child closed stdout
    buffer_.append(chunk, static_cast<std::size_t>(got));
  }
}

std::optional<nlohmann::json> AvrsimProcess::next_json(std::chrono::milliseconds timeout) {
  std::string line;
  if (!read_line(line, timeout)) return std::nullopt;
  return nlohmann::json::parse(line);  // throws on a non-JSON line: stdout must carry only JSON
}

std::optional<nlohmann::json> AvrsimProcess::next_event(const std::string& event, std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (Clock::now() < deadline) {
    auto j = next_json(std::chrono::milliseconds(remaining_ms(deadline)));
    if (!j) return std::nullopt;
    if (j->value("event", "") == event) return j;
  }
  return std::nullopt;
}

void AvrsimProcess::close_stdin() {
  if (stdin_fd_ >= 0) close(stdin_fd_);
  stdin_fd_ = -1;
}

void AvrsimProcess::send_signal(int sig) {
  if (!exit_status_) kill(pid_, sig);
}

std::optional<int> AvrsimProcess::wait_exit(std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (!exit_status_) {
    // Keep draining stdout so a child blocked on a full pipe can finish.
    pollfd pfd{stdout_fd_, POLLIN, 0};
    if (poll(&pfd, 1, 0) > 0) {
      char chunk[4096];
      const ssize_t got = read(stdout_fd_, chunk, sizeof chunk);
      if (got > 0) buffer_.append(chunk, static_cast<std::size_t>(got));
    }
    int status = 0;
    const pid_t r = waitpid(pid_, &status, WNOHANG);
    if (r == pid_) {
      exit_status_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      break;
    }
    if (Clock::now() >= deadline) return std::nullopt;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return exit_status_;
}

std::string AvrsimProcess::stderr_text() const {
  std::ifstream in(stderr_path_);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

PtyClient::PtyClient(const std::string& path) {
  fd_ = open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd_ < 0) throw std::runtime_error("open " + path + ": " + std::strerror(errno));
}

PtyClient::~PtyClient() {
  if (fd_ >= 0) close(fd_);
}

void PtyClient::write_all(const std::vector<unsigned char>& bytes) {
  std::size_t done = 0;
  // Fails only when the simulator stops taking bytes for 10 s, however long the whole write is.
  auto deadline = Clock::now() + std::chrono::seconds(10);
  while (done < bytes.size()) {
    const ssize_t n = write(fd_, bytes.data() + done, bytes.size() - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
      deadline = Clock::now() + std::chrono::seconds(10);
    } else if (n < 0 && errno != EAGAIN && errno != EINTR) {
      throw std::runtime_error(std::string("pty write: ") + std::strerror(errno));
    } else {
      if (Clock::now() > deadline) throw std::runtime_error("pty write: simulator not consuming input");
      pollfd pfd{fd_, POLLOUT, 0};
      poll(&pfd, 1, 10);
    }
  }
}

std::vector<unsigned char> PtyClient::read_exactly(std::size_t count, std::chrono::milliseconds timeout) {
  std::vector<unsigned char> got;
  const auto deadline = Clock::now() + timeout;
  while (got.size() < count) {
    pollfd pfd{fd_, POLLIN, 0};
    if (poll(&pfd, 1, remaining_ms(deadline)) <= 0) break;
    unsigned char chunk[1024];
    const ssize_t n = read(fd_, chunk, std::min(sizeof chunk, count - got.size()));
    if (n > 0) got.insert(got.end(), chunk, chunk + n);
  }
  return got;
}

std::vector<unsigned char> PtyClient::read_until_quiet(std::chrono::milliseconds quiet, std::chrono::milliseconds timeout) {
  std::vector<unsigned char> got;
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    const int wait = std::min(static_cast<int>(quiet.count()), remaining_ms(deadline));
    pollfd pfd{fd_, POLLIN, 0};
    if (wait <= 0 || poll(&pfd, 1, wait) <= 0) break;
    unsigned char chunk[1024];
    const ssize_t n = read(fd_, chunk, sizeof chunk);
    if (n > 0) got.insert(got.end(), chunk, chunk + n);
  }
  return got;
}

}  // namespace telearm::test
