// devtools_commands.cpp — what a first run with a real board needs: `telearm ports` (the serial
// ports, what is probably on each, whether this user may open them), `telearm flash` (the built
// firmware onto an Arduino Uno through avrdude, then IDENTIFY over the link) and `telearm doctor`
// (one line per thing a first run trips on, with the fix).
//
// Exit codes: 0 success (doctor: every required check passed); 1 a check or the device failed
// (doctor: a required check failed); 2 bad arguments.
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fmt/format.h>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"
#include "intel_hex.hpp"
#include "resources.hpp"
#include "serial_ports.hpp"
#include "telearm/link/serial_transport.hpp"
#include "telearm/link/session.hpp"

namespace telearm::cli {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

constexpr const char* kFirmwareName = "telearm-fw";       // firmware/core/firmware_info.hpp kDeviceName
constexpr std::size_t kUnoSketchBytesMax = 32768 - 512;   // ATmega328P flash minus Optiboot

std::string find_in_path(const std::string& name) {
  if (name.find('/') != std::string::npos) return access(name.c_str(), X_OK) == 0 ? name : std::string();
  const char* path = std::getenv("PATH");
  std::string p = path ? path : "/usr/local/bin:/usr/bin:/bin";
  std::size_t start = 0;
  while (start <= p.size()) {
    const std::size_t colon = p.find(':', start);
    const std::string dir = p.substr(start, colon == std::string::npos ? std::string::npos : colon - start);
    const std::string candidate = (dir.empty() ? std::string(".") : dir) + "/" + name;
    if (access(candidate.c_str(), X_OK) == 0 && !fs::is_directory(candidate)) return candidate;
    if (colon == std::string::npos) break;
    start = colon + 1;
  }
  return {};
}

struct ProcessResult {
  bool started = false, timed_out = false;
  int exit_code = -1;  // -1: killed by a signal or not run
  std::string output;  // stdout and stderr together
};

// Runs argv (no shell) with its output captured, killed after `deadline`.
ProcessResult run_captured(const std::vector<std::string>& argv, std::chrono::milliseconds deadline) {
  ProcessResult r;
  int fds[2];
  if (pipe(fds) != 0) return r;
  const pid_t pid = fork();
  if (pid < 0) {
    close(fds[0]);
    close(fds[1]);
    return r;
  }
  if (pid == 0) {
    dup2(fds[1], STDOUT_FILENO);
    dup2(fds[1], STDERR_FILENO);
    close(fds[0]);
    const int null = open("/dev/null", O_RDONLY);
    if (null >= 0) dup2(null, STDIN_FILENO);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    execvp(args[0], args.data());
    _exit(127);
  }
  close(fds[1]);
  r.started = true;
  const auto end = std::chrono::steady_clock::now() + deadline;
  char buf[4096];
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
    if (left <= 0ms) {
      r.timed_out = true;
      kill(pid, SIGKILL);
      break;
    }
    pollfd p{fds[0], POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(left.count())) <= 0) continue;
    const ssize_t n = read(fds[0], buf, sizeof buf);
    if (n <= 0) break;
    if (r.output.size() < 65536) r.output.append(buf, static_cast<std::size_t>(n));
  }
  close(fds[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  if (WIFEXITED(status)) r.exit_code = WEXITSTATUS(status);
  if (r.exit_code == 127 && r.output.empty()) r.started = false;
  return r;
}

std::string first_line(const std::string& s) {
  const auto nl = s.find('\n');
  return nl == std::string::npos ? s : s.substr(0, nl);
}

std::string shell_quote(const std::string& s) {
  if (!s.empty() && s.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-+=/.:,@%") == std::string::npos)
    return s;
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// The HEX, parsed and checked to be telearm's firmware for the Uno: Throws invalid_argument.
HexImage load_our_hex(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(fmt::format("--hex: cannot read '{}': {}", path, std::strerror(errno)));
  HexImage img = parse_intel_hex(in, "--hex " + path);
  const std::vector<std::uint8_t> flat = img.flat();
  const std::string name = kFirmwareName;
  const auto it = std::search(flat.begin(), flat.end(), name.begin(), name.end());
  if (it == flat.end())
    throw std::invalid_argument(fmt::format("--hex {}: not telearm's firmware: its {} bytes do not contain the device name '{}' "
                                            "(expected firmware/'s build, build/release/firmware/telearm_fw.hex)",
                                            path, img.size(), name));
  if (img.end() > kUnoSketchBytesMax)
    throw std::invalid_argument(fmt::format("--hex {}: ends at byte {}, past the {} bytes an Uno has for a sketch (32 KB minus the bootloader)",
                                            path, img.end(), kUnoSketchBytesMax));
  return img;
}

PortRoots roots_with(const std::string& sys, const std::string& dev) {
  PortRoots r = port_roots_from_env();
  if (!sys.empty()) r.sys = sys;
  if (!dev.empty()) r.dev = dev;
  return r;
}

nlohmann::json port_json(const SerialPort& p) {
  nlohmann::json users = nlohmann::json::array();
  for (const auto& u : p.users) users.push_back({{"pid", u.pid}, {"name", u.name}});
  return {{"device", p.device},       {"by_id", p.by_id},       {"vendor_id", p.vendor_id},     {"product_id", p.product_id},
          {"manufacturer", p.manufacturer}, {"product", p.product}, {"serial", p.serial},       {"driver", p.driver},
          {"hint", p.hint},           {"bus_adapter", p.bus_adapter}, {"exists", p.exists},   {"can_open", p.can_open},
          {"permission", p.permission}, {"users", users}};
}

// ports ----------------------------------------------------------------------------------------
void add_ports_command(CLI::App& app) {
  struct PortsCli {
    std::vector<std::string> devices;
    std::string sys, dev;
    bool json = false;
  };
  auto o = std::make_shared<PortsCli>();
  CLI::App* cmd = app.add_subcommand("ports", "List serial ports (ttyUSB*, ttyACM*): USB ids, the likely board or adapter, whether you may open them");
  cmd->add_option("devices", o->devices, "Describe these devices instead (any tty, e.g. /dev/ttyACM0 or a pty)");
  cmd->add_option("--sysfs-root", o->sys, "Read sysfs here instead of /sys (default: $TELEARM_SYSFS_ROOT or /sys)");
  cmd->add_option("--dev-root", o->dev, "Look for devices here instead of /dev (default: $TELEARM_DEV_ROOT or /dev)");
  cmd->add_flag("--json", o->json, "One JSON array instead of text");
  cmd->callback([o] {
    const PortRoots roots = roots_with(o->sys, o->dev);
    std::error_code ec;
    if (!fs::is_directory(roots.sys, ec)) throw std::invalid_argument(fmt::format("--sysfs-root: expected a directory, got '{}'", roots.sys));
    if (!fs::is_directory(roots.dev, ec)) throw std::invalid_argument(fmt::format("--dev-root: expected a directory, got '{}'", roots.dev));
    std::vector<SerialPort> ports;
    if (o->devices.empty()) {
      ports = list_serial_ports(roots);
    } else {
      for (const auto& d : o->devices) ports.push_back(describe_port(d, roots));
    }
    if (o->json) {
      nlohmann::json arr = nlohmann::json::array();
      for (const auto& p : ports) arr.push_back(port_json(p));
      std::printf("%s\n", arr.dump(2).c_str());
    } else if (ports.empty()) {
      std::printf("no serial ports (%s/ttyUSB*, %s/ttyACM*): plug the board in (a charge-only USB cable shows nothing); "
                  "`dmesg | tail` says what the kernel saw\n",
                  roots.dev.c_str(), roots.dev.c_str());
    } else {
      for (const auto& p : ports) std::printf("%s\n", describe_line(p).c_str());
    }
    bool missing = false;
    for (const auto& p : ports) missing = missing || !p.exists;
    if (missing) throw CLI::RuntimeError(1);
  });
}

// flash ----------------------------------------------------------------------------------------
void add_flash_command(CLI::App& app) {
  struct FlashCli {
    std::string port, hex, avrdude = "avrdude", sys, dev;
    unsigned baud = 115200;
    bool dry_run = false, force = false, no_identify = false;
    double identify_timeout_s = 10;
  };
  auto o = std::make_shared<FlashCli>();
  CLI::App* cmd = app.add_subcommand("flash", "Write telearm's firmware to an Arduino Uno with avrdude, then check it answers IDENTIFY");
  cmd->add_option("--port", o->port, "The board's serial port (default: the one Arduino-like port there is; see telearm ports)");
  cmd->add_option("--hex", o->hex, "Firmware image (default: the built or installed telearm_fw.hex)");
  cmd->add_option("--baud", o->baud, "Bootloader baud rate (Uno's Optiboot: 115200; old Nano bootloader: 57600)")->capture_default_str();
  cmd->add_option("--avrdude", o->avrdude, "The avrdude program to run")->capture_default_str();
  cmd->add_flag("--dry-run", o->dry_run, "Check the image and the port, print the avrdude command, write nothing");
  cmd->add_flag("--force", o->force, "Flash even a port that looks like a servo-bus adapter");
  cmd->add_flag("--no-identify", o->no_identify, "Do not check the written firmware over the link afterwards");
  cmd->add_option("--identify-timeout-s", o->identify_timeout_s, "How long the board may take to answer after the write")->capture_default_str();
  cmd->add_option("--sysfs-root", o->sys, "sysfs for the port look-up (as in telearm ports)");
  cmd->add_option("--dev-root", o->dev, "/dev for the port look-up (as in telearm ports)");
  cmd->callback([o] {
    if (o->baud == 0) throw std::invalid_argument("--baud: expected a baud rate such as 115200, got 0");
    if (!(o->identify_timeout_s > 0 && o->identify_timeout_s <= 120))
      throw std::invalid_argument(fmt::format("--identify-timeout-s: expected 0 < s <= 120, got {}", o->identify_timeout_s));
    std::string hex = o->hex;
    if (hex.empty()) {
      const ResourcePath r = find_firmware_hex();
      if (r.path.empty())
        fail(fmt::format("firmware image not found (looked at {}): build it (make run builds it; cmake --build build/release "
                         "--target telearm_firmware) or give --hex FILE", r.tried));
      hex = r.path;
    }
    const HexImage img = load_our_hex(hex);
    const PortRoots roots = roots_with(o->sys, o->dev);
    std::string port = o->port;
    if (port.empty()) {
      std::vector<SerialPort> boards;
      std::string seen;
      for (const auto& p : list_serial_ports(roots)) {
        seen += (seen.empty() ? "" : ", ") + p.device;
        if (!p.bus_adapter) boards.push_back(p);
      }
      if (boards.empty())
        fail(seen.empty() ? fmt::format("no serial port found ({}/ttyUSB*, {}/ttyACM*): plug the Uno in, or give --port DEV", roots.dev, roots.dev)
                          : fmt::format("no board-like serial port among {} (servo-bus adapters are not flashed): give --port DEV", seen));
      if (boards.size() > 1) fail(fmt::format("several serial ports ({}): say which one with --port DEV (telearm ports tells them apart)", seen));
      port = boards.front().device;
      std::fprintf(stderr, "telearm flash: port %s (%s)\n", port.c_str(), boards.front().hint.empty() ? "the only one" : boards.front().hint.c_str());
    }
    const SerialPort p = describe_port(port, roots);
    if (!p.exists) fail("--port: " + p.permission);
    struct stat st {};
    if (stat(port.c_str(), &st) == 0 && !S_ISCHR(st.st_mode))
      fail(fmt::format("--port {}: expected a serial device (a character device such as /dev/ttyACM0), got a {}", port,
                       S_ISDIR(st.st_mode) ? "directory" : "regular file or other non-device"));
    if (!p.can_open) fail("--port: " + p.permission);
    if (p.bus_adapter && !o->force)
      fail(fmt::format("--port {}: looks like {}, not an Arduino: refusing to flash it (--force to do it anyway)", port, p.hint));
    if (!p.users.empty()) {
      std::string who;
      for (const auto& u : p.users) who += fmt::format("{}pid {} ({})", who.empty() ? "" : ", ", u.pid, u.name);
      fail(fmt::format("--port {}: in use by {}: stop that first (a telearm run on this port, a serial monitor)", port, who));
    }
    const std::vector<std::string> argv = {o->avrdude, "-p", "atmega328p", "-c", "arduino", "-P", port, "-b", std::to_string(o->baud),
                                           "-D", "-U", "flash:w:" + hex + ":i"};
    std::string line;
    for (const auto& a : argv) line += (line.empty() ? "" : " ") + shell_quote(a);
    std::fprintf(stderr, "telearm flash: %s: telearm firmware, %zu bytes (0x0000..0x%04x)\n", hex.c_str(), img.size(), img.end() - 1);
    if (o->dry_run) {
      std::printf("%s\n", line.c_str());
      return;
    }
    if (find_in_path(o->avrdude).empty())
      fail(fmt::format("avrdude not found ('{}'): install it (sudo apt-get install avrdude), or give --avrdude PATH", o->avrdude));
    std::printf("%s\n", line.c_str());
    std::fflush(stdout);
    // avrdude writes, then reads the flash back and compares (its default verify).
    const ProcessResult r = run_captured(argv, 180s);
    std::fputs(r.output.c_str(), stderr);
    if (!r.started) fail(fmt::format("could not run '{}'", o->avrdude));
    if (r.timed_out) fail("avrdude did not finish within 180 s (stopped): is the board an Uno, and --baud its bootloader's rate?");
    if (r.exit_code != 0)
      fail(fmt::format("avrdude failed (exit {}): see its output above; 'not in sync' usually means the wrong port, board or --baud "
                       "(Uno 115200, old Nano bootloader 57600)", r.exit_code));
    if (o->no_identify) {
      std::printf("telearm flash: written and verified by avrdude\n");
      return;
    }
    // The board resets into the new firmware (and again when the link opens the port).
    try {
      link::Session s(link::serial_factory(port, 115200));
      const auto timeout = std::chrono::milliseconds(static_cast<long>(o->identify_timeout_s * 1000));
      const link::DeviceInfo info = s.wait_connected(timeout);
      if (info.name != kFirmwareName)
        fail(fmt::format("the board answers as '{}', expected '{}': the write did not take", info.name, kFirmwareName));
      std::printf("telearm flash: written, verified, and the board answers IDENTIFY: %s %u.%u.%u, protocol %u, %u servos\n",
                  info.name.c_str(), info.fw_major, info.fw_minor, info.fw_patch, info.protocol_version, info.servo_count);
    } catch (const link::LinkError& e) {
      fail(fmt::format("avrdude wrote and verified the image, but the board does not answer IDENTIFY on {}: {}", port, e.what()));
    }
  });
}

// doctor ---------------------------------------------------------------------------------------
struct Doctor {
  int failures = 0, warnings = 0;
  void ok(const std::string& what) { std::printf("ok    %s\n", what.c_str()); }
  void warn(const std::string& what) {
    ++warnings;
    std::printf("warn  %s\n", what.c_str());
  }
  void bad(const std::string& what) {
    ++failures;
    std::printf("FAIL  %s\n", what.c_str());
  }
  void info(const std::string& what) { std::printf("--    %s\n", what.c_str()); }
};

std::string where(const ResourcePath& r) { return r.path + " (" + r.origin + ")"; }

// Binds the address like the server would (SO_REUSEADDR), then lets it go.
std::optional<std::string> port_busy(const std::string& address, unsigned short port) {
  const int s = socket(AF_INET, SOCK_STREAM, 0);
  if (s < 0) return std::string(std::strerror(errno));
  const int one = 1;
  setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  if (inet_pton(AF_INET, address.c_str(), &a.sin_addr) != 1) {
    close(s);
    return "not an IPv4 address";
  }
  const int rc = bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a);
  const int err = errno;
  close(s);
  if (rc != 0) return std::string(std::strerror(err));
  return std::nullopt;
}

void add_doctor_command(CLI::App& app) {
  struct DoctorCli {
    std::string web, listen = "127.0.0.1", sys, dev;
    unsigned short port = 8080;
  };
  auto o = std::make_shared<DoctorCli>();
  CLI::App* cmd = app.add_subcommand("doctor", "Check what a first run needs (UI, firmware, simulator, serial ports, the web port) and say how to fix each");
  cmd->add_option("--web-dir", o->web, "Check this built UI instead of the one telearm run would find");
  cmd->add_option("--listen", o->listen, "The address telearm run will bind")->capture_default_str();
  cmd->add_option("--port", o->port, "The TCP port telearm run will listen on")->capture_default_str();
  cmd->add_option("--sysfs-root", o->sys, "sysfs for the serial-port checks (as in telearm ports)");
  cmd->add_option("--dev-root", o->dev, "/dev for the serial-port checks (as in telearm ports)");
  cmd->callback([o] {
    Doctor d;
    const bool installed = !installed_data_dir().empty();
    d.info(fmt::format("telearm {} at {} ({} layout)", TELEARM_VERSION, self_exe_path(), installed ? "installed" : "build tree"));

    // The UI telearm run serves.
    ResourcePath web = o->web.empty() ? find_web_dir() : ResourcePath{o->web, "--web-dir", o->web};
    if (!web.path.empty() && fs::is_regular_file(fs::path(web.path) / "index.html")) {
      d.ok("UI: " + where(web));
    } else if (!web.path.empty()) {
      d.bad(fmt::format("UI: {} from {} has no index.html: point it at a built UI (web/dist after npm run build), or unset it", web.path, web.origin));
    } else {
      d.bad(fmt::format("UI: not built (looked at {}): make run builds it (or cmake --build build/release --target telearm_web)", web.tried));
    }

    // Built-in models (so101's URDF and meshes).
    const ResourcePath models = find_models_dir();
    if (!models.path.empty() && fs::is_regular_file(fs::path(models.path) / "so101" / "so101_new_calib.urdf"))
      d.ok("models: " + where(models));
    else if (!models.path.empty())
      d.bad(fmt::format("models: {} from {} has no so101/so101_new_calib.urdf: point it at models/ of the source or share/telearm/models", models.path, models.origin));
    else
      d.bad(fmt::format("models: not found (looked at {}): reinstall, or set TELEARM_MODELS_DIR to the source tree's models/", models.tried));

    // The firmware, for the simulator (ELF) and for flashing (HEX).
    const ResourcePath elf = find_firmware_elf();
    const bool elf_ok = !elf.path.empty() && fs::is_regular_file(elf.path);
    if (elf_ok)
      d.ok("firmware ELF: " + where(elf));
    else
      d.bad(fmt::format("firmware ELF: not found ({}): make run builds it (needs gcc-avr, avr-libc: deps/debian.txt), or set TELEARM_FIRMWARE_ELF",
                        elf.path.empty() ? "looked at " + elf.tried : elf.path + " from " + elf.origin));
    const ResourcePath hex = find_firmware_hex();
    if (hex.path.empty()) {
      d.warn(fmt::format("firmware HEX (for telearm flash): not found (looked at {}): built with the ELF", hex.tried));
    } else {
      try {
        const HexImage img = load_our_hex(hex.path);
        d.ok(fmt::format("firmware HEX: {} ({} bytes)", where(hex), img.size()));
      } catch (const std::exception& e) {
        d.warn(fmt::format("firmware HEX: {}", e.what()));
      }
    }

    // The simulator: run the firmware in it for a moment of simulated time.
    const ResourcePath sim = find_avrsim_exe();
    if (sim.path.empty()) {
      d.bad(fmt::format("telearm-avrsim: not found (looked at {}): make run builds it (needs simavr, libsimavr-dev), or set TELEARM_AVRSIM", sim.tried));
    } else if (!elf_ok) {
      d.bad(fmt::format("telearm-avrsim: {} not tried (no firmware ELF to run in it)", where(sim)));
    } else {
      const ProcessResult r = run_captured({sim.path, "--elf", elf.path, "--speed", "0", "--duration-s", "0.05"}, 20s);
      if (r.started && r.exit_code == 0 && r.output.find("\"ready\"") != std::string::npos)
        d.ok(fmt::format("telearm-avrsim: {} runs the firmware in simavr", where(sim)));
      else
        d.bad(fmt::format("telearm-avrsim: {} does not run the firmware ({}): {}", where(sim),
                          !r.started ? "could not start it" : r.timed_out ? "no exit within 20 s" : fmt::format("exit {}", r.exit_code),
                          first_line(r.output).empty() ? "no output" : first_line(r.output)));
    }

    // Where recordings and calibrations are saved.
    const fs::path data = fs::path(default_recording_path()).parent_path();
    std::error_code ec;
    fs::create_directories(data, ec);
    if (!ec && access(data.c_str(), W_OK) == 0)
      d.ok("data directory: " + data.string() + " (recordings, calibrations)");
    else
      d.bad(fmt::format("data directory: cannot write {} ({}): set XDG_DATA_HOME to a writable directory, or give telearm run --db FILE",
                        data.string(), ec ? ec.message() : std::strerror(errno)));

    // The listen port.
    if (const auto busy = port_busy(o->listen, o->port))
      d.bad(fmt::format("web port: cannot listen on {}:{} ({}): another program has it (a telearm run still going? `ss -ltnp` names it); "
                        "stop it, or run with --port N (0: any free port)", o->listen, o->port, *busy));
    else
      d.ok(fmt::format("web port: {}:{} is free", o->listen, o->port));

    // Whether the browser can reach the printed link: a loopback address opens only on this
    // machine, which is not where the browser is when this shell came over SSH.
    const bool loopback = o->listen.rfind("127.", 0) == 0 || o->listen == "::1" || o->listen == "localhost";
    if (const char* ssh = std::getenv("SSH_CONNECTION"); ssh && *ssh && loopback)
      d.warn(fmt::format("browser: this shell came over SSH, and the link (http://{}:{}/...) opens only on this machine: forward it "
                         "(ssh -L {}:127.0.0.1:{} THIS-HOST, then open the link on yours) or give telearm run --listen an address "
                         "the browser's machine reaches",
                         o->listen, o->port, o->port, o->port));
    else if (loopback)
      d.ok(fmt::format("browser: the link (http://{}:{}/...) opens in a browser on this machine", o->listen, o->port));
    else
      d.info(fmt::format("browser: the link uses {}: other machines reach it if their network and firewall let them", o->listen));

    // Serial ports (only a real arm needs one).
    const PortRoots roots = roots_with(o->sys, o->dev);
    const std::vector<SerialPort> ports = list_serial_ports(roots);
    if (ports.empty()) d.info("serial ports: none (ttyUSB*, ttyACM*): fine for the simulated arm; plug a board in for a real one");
    for (const auto& p : ports) {
      const std::string what = p.device + (p.hint.empty() ? "" : " (" + p.hint + ")");
      if (!p.can_open)
        d.warn("serial port " + what + ": " + p.permission);
      else if (!p.users.empty())
        d.warn(fmt::format("serial port {}: in use by pid {} ({}): close it there before telearm uses it", what, p.users.front().pid, p.users.front().name));
      else
        d.ok("serial port " + what + ": you may open it");
    }

    // Tools: flashing, building the UI, the browser tests.
    if (const std::string avrdude = find_in_path("avrdude"); !avrdude.empty())
      d.ok("avrdude: " + avrdude + " (telearm flash)");
    else
      d.warn("avrdude: not found: telearm flash needs it (sudo apt-get install avrdude)");
    if (!installed) {
      const std::string node = find_in_path("node");
      const ProcessResult r = node.empty() ? ProcessResult{} : run_captured({node, "--version"}, 10s);
      int major = 0;
      if (r.exit_code == 0 && r.output.size() > 1 && r.output[0] == 'v') major = std::atoi(r.output.c_str() + 1);
      if (node.empty())
        d.warn("Node.js (builds the UI): not found: sudo apt-get install nodejs npm (Debian 12's 18.19 or newer)");
      else if (major < 18)
        d.warn(fmt::format("Node.js (builds the UI): {} is {}: the UI's build tools need 18 or newer (web/package.json)", node, first_line(r.output)));
      else
        d.ok(fmt::format("Node.js (builds the UI): {} {}", node, first_line(r.output)));
    }
    const std::string chromium = find_in_path("chromium").empty() ? find_in_path("chromium-browser") : find_in_path("chromium");
    if (!chromium.empty())
      d.ok("chromium (browser tests, optional): " + chromium);
    else
      d.info("chromium (browser tests, optional): not found; make test installs it");

    if (d.failures > 0) {
      std::printf("doctor: %d problem%s to fix before telearm run works (%d warning%s)\n", d.failures, d.failures == 1 ? "" : "s", d.warnings,
                  d.warnings == 1 ? "" : "s");
      throw CLI::RuntimeError(1);
    }
    std::printf("doctor: ready for telearm run (%d warning%s)\n", d.warnings, d.warnings == 1 ? "" : "s");
  });
}

}  // namespace

void add_devtools_commands(CLI::App& app) {
  add_ports_command(app);
  add_flash_command(app);
  add_doctor_command(app);
}

}  // namespace telearm::cli
