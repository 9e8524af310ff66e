// main.cpp — telearm-bussim: emulated serial-bus servos (Feetech STS or Dynamixel X) on a pty.
//
// Opens a pty of its own and serves a BusEmulator (src/telearm/bus/emulator.hpp) on it:
//   line 1: {"event":"ready","pty":"/dev/pts/N","protocol":..,"model":..,"ids":[..],"pid":..}
//   last  : {"event":"stop","reason":..,<emulator counters>}
// The host opens "pty" like a USB-serial adapter (the baud setting is ignored). Diagnostics go
// to stderr; stdout carries only JSON lines. Reference: docs/bus-servos.md.
//
// stdin takes fault commands while it serves, one a line, named like the options (tests break
// a working bus with them; each is answered by a {"event":"faults",...} line with the new set):
//   drop P | corrupt P | late-ms N | silent-id ID | silent-id none | error-bits ID:BITS | clear
// With --exit-on-stdin-eof it stops when stdin closes (a parent's pipe: it dies with its parent).
//
// --control-pty LINK opens a second pty and links LINK to it (removed at exit; the ready line
// carries "control_pty" and "control_link"): a test that did not start this process — `telearm
// run --leader bussim` starts it — moves the servos "by hand" and reads registers back through
// it, one command a line, each answered by one line:
//   pos ID TICKS   -> "ok" | "error: ..."   (Present_Position; only while the servo's torque is off)
//   get ID NAME    -> "ok VALUE" | "error: ..."   (any register, e.g. get 3 Torque_Enable)
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <termios.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <array>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "telearm/bus/emulator.hpp"

namespace {

std::atomic<bool> g_stop{false};
std::atomic<bool> g_stdin_closed{false};
volatile std::sig_atomic_t g_signal = 0;
void on_stop_signal(int sig) {
  g_signal = sig;
  g_stop = true;
}

std::runtime_error sys_error(const std::string& what) { return std::runtime_error(what + ": " + std::strerror(errno)); }

int parse_int(const std::string& text, int lo, int hi, const std::string& what) {
  std::size_t used = 0;
  int v = 0;
  try {
    v = std::stoi(text, &used, 0);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || text.empty() || v < lo || v > hi)
    throw std::invalid_argument(what + " '" + text + "' (expected an integer " + std::to_string(lo) + ".." +
                                std::to_string(hi) + ")");
  return v;
}

std::vector<std::uint8_t> parse_ids(const std::string& text) {
  std::vector<std::uint8_t> ids;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) ids.push_back(static_cast<std::uint8_t>(parse_int(item, 0, 253, "--ids entry")));
  if (ids.empty()) throw std::invalid_argument("--ids '" + text + "' (expected a list like 1,2,3)");
  return ids;
}

nlohmann::ordered_json faults_json(const telearm::bus::EmulatorOptions& o) {
  nlohmann::ordered_json bits = nlohmann::ordered_json::object();
  for (const auto& [id, b] : o.error_bits) bits[std::to_string(id)] = b;
  return {{"event", "faults"},
          {"drop", o.drop_probability},
          {"corrupt", o.corrupt_probability},
          {"late_ms", o.late_ms},
          {"silent_id", o.silent_id ? nlohmann::ordered_json(*o.silent_id) : nlohmann::ordered_json(nullptr)},
          {"error_bits", bits}};
}

void parse_error_bits(const std::string& spec, std::map<std::uint8_t, std::uint8_t>& out) {
  const auto colon = spec.find(':');
  if (colon == std::string::npos) throw std::invalid_argument("error-bits '" + spec + "' (expected ID:BITS, e.g. 2:0x20)");
  const auto id = static_cast<std::uint8_t>(parse_int(spec.substr(0, colon), 0, 253, "error-bits id"));
  const auto bits = static_cast<std::uint8_t>(parse_int(spec.substr(colon + 1), 0, 255, "error-bits bits"));
  if (bits == 0) out.erase(id);
  else out[id] = bits;
}

double parse_probability(const std::string& text, const std::string& what) {
  std::size_t used = 0;
  double v = -1;
  try {
    v = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || text.empty() || !(v >= 0.0 && v <= 1.0))
    throw std::invalid_argument(what + " '" + text + "' (expected a probability 0..1)");
  return v;
}

// One stdin command applied to `o` (the fault fields); throws std::invalid_argument naming the forms.
void apply_command(const std::string& line, telearm::bus::EmulatorOptions& o) {
  std::istringstream in(line);
  std::string key, value, extra;
  in >> key >> value >> extra;
  if (key == "clear" && value.empty()) {
    o.drop_probability = o.corrupt_probability = 0;
    o.late_ms = 0;
    o.silent_id.reset();
    o.error_bits.clear();
  } else if (key == "drop" && !value.empty() && extra.empty()) {
    o.drop_probability = parse_probability(value, "drop");
  } else if (key == "corrupt" && !value.empty() && extra.empty()) {
    o.corrupt_probability = parse_probability(value, "corrupt");
  } else if (key == "late-ms" && !value.empty() && extra.empty()) {
    o.late_ms = parse_int(value, 0, 60000, "late-ms");
  } else if (key == "silent-id" && !value.empty() && extra.empty()) {
    if (value == "none") o.silent_id.reset();
    else o.silent_id = static_cast<std::uint8_t>(parse_int(value, 0, 253, "silent-id"));
  } else if (key == "error-bits" && !value.empty() && extra.empty()) {
    parse_error_bits(value, o.error_bits);
  } else {
    throw std::invalid_argument("command '" + line +
                                "' (expected: drop P | corrupt P | late-ms N | silent-id ID|none | error-bits ID:BITS | clear)");
  }
}

// One control-pty command against the emulator: the answer line (without its newline).
std::string control_command(const std::string& line, telearm::bus::BusEmulator& emulator) {
  std::istringstream in(line);
  std::string key, id_text, value, extra;
  in >> key >> id_text >> value >> extra;
  const char* const forms = "expected: pos ID TICKS | get ID REGISTER";
  try {
    if (key == "pos" && !value.empty() && extra.empty()) {
      const auto id = static_cast<std::uint8_t>(parse_int(id_text, 0, 253, "pos id"));
      std::size_t used = 0;
      long long ticks = 0;
      try {
        ticks = std::stoll(value, &used, 10);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used != value.size()) throw std::invalid_argument("pos ticks '" + value + "' (expected an integer)");
      emulator.set_present_position(id, ticks);
      return "ok";
    }
    if (key == "get" && !value.empty() && extra.empty()) {
      const auto id = static_cast<std::uint8_t>(parse_int(id_text, 0, 253, "get id"));
      return "ok " + std::to_string(emulator.get(id, value));
    }
    return "error: command '" + line + "' (" + forms + ")";
  } catch (const std::exception& e) {
    return std::string("error: ") + e.what();
  }
}

// Serves control commands on a pty master until `stop`. Nobody on the slave reads as POLLHUP:
// wait for a test to open it.
void serve_control(int master, telearm::bus::BusEmulator& emulator, const std::atomic<bool>& stop) {
  std::string pending;
  char chunk[512];
  while (!stop) {
    pollfd pfd{master, POLLIN, 0};
    const int r = ::poll(&pfd, 1, 50);
    if (r < 0 && errno != EINTR) return;
    if (r <= 0) continue;
    if (!(pfd.revents & POLLIN)) {
      ::poll(nullptr, 0, 10);
      continue;
    }
    const ssize_t n = ::read(master, chunk, sizeof chunk);
    if (n <= 0) {
      ::poll(nullptr, 0, 10);
      continue;
    }
    pending.append(chunk, static_cast<std::size_t>(n));
    for (auto nl = pending.find('\n'); nl != std::string::npos; nl = pending.find('\n')) {
      std::string line = pending.substr(0, nl);
      pending.erase(0, nl + 1);
      if (!line.empty() && line.back() == '\r') line.pop_back();
      if (line.empty()) continue;
      const std::string answer = control_command(line, emulator) + "\n";
      std::size_t done = 0;
      while (done < answer.size() && !stop) {
        const ssize_t w = ::write(master, answer.data() + done, answer.size() - done);
        if (w > 0) done += static_cast<std::size_t>(w);
        else if (w < 0 && (errno == EAGAIN || errno == EINTR)) ::poll(nullptr, 0, 5);
        else break;
      }
    }
  }
}

// A raw pty whose slave only the other side holds; returns the master, stores the slave's name.
int open_raw_pty(std::string& name_out) {
  int master = -1;
  int slave = -1;
  std::array<char, 256> name{};
  if (openpty(&master, &slave, name.data(), nullptr, nullptr) != 0) throw sys_error("openpty");
  // Raw line discipline: bytes as they come, no echo, no CR/LF or signal handling.
  termios tio{};
  if (tcgetattr(slave, &tio) != 0) throw sys_error("tcgetattr");
  cfmakeraw(&tio);
  if (tcsetattr(slave, TCSANOW, &tio) != 0) throw sys_error("tcsetattr");
  ::close(slave);  // only the host holds the slave: replies nobody reads are not kept for later
  fcntl(master, F_SETFD, FD_CLOEXEC);
  name_out = name.data();
  return master;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "telearm-bussim: emulated Feetech or Dynamixel bus servos on a new pty.\n"
      "The first stdout line is a JSON \"ready\" event with the pty's path."};
  std::string protocol = "feetech";
  std::string model;
  std::string ids_text = "1,2,3,4,5,6";
  telearm::bus::EmulatorOptions o;
  int silent_id = -1;
  std::vector<std::string> error_bits;
  app.add_option("--protocol", protocol, "feetech or dynamixel")->capture_default_str();
  app.add_option("--model", model, "Servo model: sts3215 (feetech default), xl330-m288, xl430-w250 (dynamixel default), "
                                   "xm430-w350, xm430-w210");
  app.add_option("--ids", ids_text, "Servo IDs, comma-separated")->capture_default_str();
  app.add_option("--drop", o.drop_probability, "Probability that a status packet is not sent")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--corrupt", o.corrupt_probability, "Probability that one bit of a status packet is flipped")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--late-ms", o.late_ms, "Hold every status packet back this many ms")
      ->capture_default_str()
      ->check(CLI::Range(0, 60000));
  app.add_option("--silent-id", silent_id, "This servo never answers")->check(CLI::Range(0, 253));
  app.add_option("--error-bits", error_bits, "ID:BITS — OR BITS (e.g. 0x20) into that servo's error byte; repeatable");
  app.add_option("--seed", o.seed, "Seed of the fault injection")->capture_default_str();
  app.add_option("--tau-s", o.time_constant_s, "Time constant of the motion toward the goal, seconds")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  std::string control_link;
  app.add_option("--control-pty", control_link,
                 "Link this path to a second pty that takes 'pos ID TICKS' (move a servo by hand, torque off) and "
                 "'get ID REGISTER', answering 'ok [VALUE]' or 'error: ...'");
  bool exit_on_eof = false;
  app.add_flag("--exit-on-stdin-eof", exit_on_eof, "Stop when stdin closes (run by a parent process)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }

  try {
    o.protocol = telearm::bus::parse_protocol(protocol);
    o.model = !model.empty() ? model : (o.protocol == telearm::bus::Protocol::feetech ? "sts3215" : "xl430-w250");
    o.ids = parse_ids(ids_text);
    if (silent_id >= 0) o.silent_id = static_cast<std::uint8_t>(silent_id);
    for (const auto& spec : error_bits) parse_error_bits(spec, o.error_bits);
    telearm::bus::BusEmulator emulator(o);

    std::string name;
    const int master = open_raw_pty(name);
    int control_master = -1;
    std::string control_name;
    if (!control_link.empty()) {
      namespace fs = std::filesystem;
      std::error_code ec;
      const auto st = fs::symlink_status(control_link, ec);
      if (!ec && fs::exists(st) && !fs::is_symlink(st))
        throw std::invalid_argument("--control-pty '" + control_link + "' exists and is not a symlink (expected a free path or an old link)");
      control_master = open_raw_pty(control_name);
      fs::remove(control_link, ec);
      fs::create_symlink(control_name, control_link, ec);
      if (ec) throw std::runtime_error("--control-pty '" + control_link + "': cannot link it to " + control_name + ": " + ec.message());
    }

    struct sigaction sa{};
    sa.sa_handler = on_stop_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
    signal(SIGPIPE, SIG_IGN);

    nlohmann::ordered_json ready = {{"event", "ready"},
                                    {"pty", name},
                                    {"protocol", telearm::bus::protocol_name(o.protocol)},
                                    {"model", o.model},
                                    {"ids", o.ids},
                                    {"pid", getpid()}};
    if (control_master >= 0) {
      ready["control_pty"] = control_name;
      ready["control_link"] = control_link;
    }
    std::printf("%s\n", ready.dump().c_str());
    std::fflush(stdout);

    // Fault commands from stdin; its end stops the emulator when asked to.
    std::mutex out_mu;
    std::thread commands([&] {
      telearm::bus::EmulatorOptions faults = o;
      std::string line;
      std::string pending;
      char chunk[512];
      while (!g_stop) {
        pollfd pfd{STDIN_FILENO, POLLIN, 0};
        const int r = ::poll(&pfd, 1, 50);
        if (r <= 0) continue;
        const ssize_t n = ::read(STDIN_FILENO, chunk, sizeof chunk);
        if (n <= 0) {
          if (exit_on_eof) {
            g_stdin_closed = true;
            g_stop = true;
          }
          return;
        }
        pending.append(chunk, static_cast<std::size_t>(n));
        for (auto nl = pending.find('\n'); nl != std::string::npos; nl = pending.find('\n')) {
          line = pending.substr(0, nl);
          pending.erase(0, nl + 1);
          if (!line.empty() && line.back() == '\r') line.pop_back();
          if (line.empty()) continue;
          try {
            apply_command(line, faults);
            emulator.set_faults(faults);
            std::lock_guard lock(out_mu);
            std::printf("%s\n", faults_json(faults).dump().c_str());
            std::fflush(stdout);
          } catch (const std::exception& e) {
            std::fprintf(stderr, "telearm-bussim: %s\n", e.what());
          }
        }
      }
    });
    std::thread control;
    if (control_master >= 0) control = std::thread([&] { serve_control(control_master, emulator, g_stop); });
    telearm::bus::EmulatorServer::serve(emulator, master, g_stop);
    g_stop = true;
    commands.join();
    if (control.joinable()) control.join();
    ::close(master);
    if (control_master >= 0) {
      ::close(control_master);
      std::error_code ec;
      std::filesystem::remove(control_link, ec);
    }
    const auto st = emulator.stats();
    const nlohmann::ordered_json stop = {{"event", "stop"},
                                         {"reason", g_signal ? "signal" : g_stdin_closed ? "stdin_closed" : "pty_failed"},
                                         {"instructions", st.instructions},
                                         {"bad_instructions", st.bad_instructions},
                                         {"replies", st.replies},
                                         {"dropped", st.dropped},
                                         {"corrupted", st.corrupted},
                                         {"silenced", st.silenced}};
    std::lock_guard lock(out_mu);
    std::printf("%s\n", stop.dump().c_str());
    return g_signal || g_stdin_closed ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "telearm-bussim: error: %s\n", e.what());
    return 2;
  }
}
