// Serial port discovery from sysfs and /dev (serial_ports.hpp).
#include "serial_ports.hpp"

#include <grp.h>
#include <pwd.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fmt/format.h>
#include <fstream>

namespace telearm::cli {
namespace {

namespace fs = std::filesystem;

std::string read_attr(const fs::path& p) {
  std::ifstream in(p);
  std::string s;
  std::getline(in, s);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.pop_back();
  return s;
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool contains(const std::string& haystack, const char* needle) { return lower(haystack).find(needle) != std::string::npos; }

std::string canonical_or_empty(const fs::path& p) {
  std::error_code ec;
  const fs::path c = fs::canonical(p, ec);
  return ec ? std::string() : c.string();
}

// sysfs facts for tty NAME: the device's driver, then up the device chain to the USB device
// (the first ancestor with idVendor): ttyACM -> USB interface -> USB device; ttyUSB -> usb-serial
// port -> USB interface -> USB device.
void fill_from_sysfs(SerialPort& p, const std::string& name, const PortRoots& roots) {
  const fs::path link = fs::path(roots.sys) / "class" / "tty" / name / "device";
  const std::string dev = canonical_or_empty(link);
  if (dev.empty()) return;
  if (const std::string drv = canonical_or_empty(fs::path(dev) / "driver"); !drv.empty()) p.driver = fs::path(drv).filename().string();
  const std::string sys_root = canonical_or_empty(roots.sys);
  fs::path d = dev;
  for (int up = 0; up < 6 && !d.empty() && d.string() != sys_root && d != d.root_path(); ++up, d = d.parent_path()) {
    if (!fs::exists(d / "idVendor")) continue;
    p.vendor_id = lower(read_attr(d / "idVendor"));
    p.product_id = lower(read_attr(d / "idProduct"));
    p.manufacturer = read_attr(d / "manufacturer");
    p.product = read_attr(d / "product");
    p.serial = read_attr(d / "serial");
    break;
  }
}

void fill_by_id(SerialPort& p, const PortRoots& roots) {
  const fs::path dir = fs::path(roots.dev) / "serial" / "by-id";
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return;
  const std::string target = canonical_or_empty(p.device);
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (!target.empty() && canonical_or_empty(e.path()) == target) p.by_id.push_back(e.path().string());
  }
  std::sort(p.by_id.begin(), p.by_id.end());
}

bool user_in_group_db(gid_t gid) {
  const passwd* pw = getpwuid(getuid());
  if (!pw) return false;
  if (pw->pw_gid == gid) return true;
  const group* g = getgrgid(gid);
  if (!g) return false;
  for (char** m = g->gr_mem; m && *m; ++m)
    if (std::strcmp(*m, pw->pw_name) == 0) return true;
  return false;
}

void fill_access(SerialPort& p) {
  struct stat st {};
  if (stat(p.device.c_str(), &st) != 0) {
    p.exists = false;
    p.permission = fmt::format("{} does not exist ({}): is the board plugged in? `telearm ports` lists the ports there are", p.device,
                               std::strerror(errno));
    return;
  }
  if (access(p.device.c_str(), R_OK | W_OK) == 0) {
    p.can_open = true;
    return;
  }
  const int err = errno;
  const group* g = getgrgid(st.st_gid);
  const std::string group = g ? g->gr_name : std::to_string(st.st_gid);
  if (err != EACCES && err != EPERM) {
    p.permission = fmt::format("cannot check {}: {}", p.device, std::strerror(err));
  } else if (user_in_group_db(st.st_gid)) {
    p.permission = fmt::format("no read/write permission on {} (group {}, mode {:o}): you are in group '{}' but this login "
                               "session started before that; log out and back in (or run `newgrp {}`)",
                               p.device, group, st.st_mode & 0777, group, group);
  } else if (group == "dialout") {
    p.permission = fmt::format("no read/write permission on {} (group dialout, mode {:o}): {}", p.device, st.st_mode & 0777,
                               dialout_hint(p.device));
  } else {
    p.permission = fmt::format("no read/write permission on {} (group {}, mode {:o}): ask for access to it (group '{}'), "
                               "or run telearm as a user that has it",
                               p.device, group, st.st_mode & 0777, group);
  }
}

void fill_users(SerialPort& p, const PortRoots& roots) {
  const std::string target = canonical_or_empty(p.device);
  if (target.empty()) return;
  std::error_code ec;
  const pid_t self = getpid();
  for (const auto& proc : fs::directory_iterator(roots.proc, ec)) {
    const std::string pid_s = proc.path().filename().string();
    if (pid_s.empty() || !std::all_of(pid_s.begin(), pid_s.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); }))
      continue;
    const pid_t pid = static_cast<pid_t>(std::stol(pid_s));
    if (pid == self) continue;
    std::error_code fd_ec;
    for (const auto& fd : fs::directory_iterator(proc.path() / "fd", fd_ec)) {
      std::error_code rl_ec;
      const fs::path to = fs::read_symlink(fd.path(), rl_ec);
      if (!rl_ec && to.string() == target) {
        p.users.push_back({pid, read_attr(proc.path() / "comm")});
        break;
      }
    }
  }
}

SerialPort describe(const std::string& device, const std::string& name, const PortRoots& roots) {
  SerialPort p;
  p.device = device;
  fill_from_sysfs(p, name, roots);
  fill_by_id(p, roots);
  if (!p.vendor_id.empty()) p.hint = usb_hint(p.vendor_id, p.product_id, p.product, &p.bus_adapter);
  fill_access(p);
  fill_users(p, roots);
  return p;
}

}  // namespace

PortRoots port_roots_from_env() {
  PortRoots r;
  if (const char* s = std::getenv("TELEARM_SYSFS_ROOT"); s && *s) r.sys = s;
  if (const char* d = std::getenv("TELEARM_DEV_ROOT"); d && *d) r.dev = d;
  return r;
}

std::string usb_hint(const std::string& vid, const std::string& pid, const std::string& product, bool* bus_adapter) {
  bool bus = false;
  std::string h;
  const std::string id = vid + ":" + pid;
  if (contains(product, "u2d2") || contains(product, "dynamixel")) {
    bus = true;
    h = "a Robotis Dynamixel bus adapter (" + product + ")";
  } else if (id == "2341:0043" || id == "2341:0243" || id == "2a03:0043") {
    h = "an Arduino Uno R3 (ATmega16U2 USB bridge): the board telearm's firmware is built for";
  } else if (id == "2341:0001") {
    h = "an Arduino Uno (ATmega8U2 USB bridge): the board telearm's firmware is built for";
  } else if (vid == "2341" || vid == "2a03") {
    h = "an Arduino board (not an Uno: the firmware is built for the Uno's ATmega328P)";
  } else if (id == "1a86:7523") {
    h = "a CH340 USB-serial chip: most Uno and Nano clones (an ATmega328P: the firmware runs on it), some servo-bus adapters";
  } else if (id == "1a86:55d3") {
    bus = true;
    h = "a CH343 USB-serial chip: the Waveshare bus servo adapter of SO-100/SO-101 arms (Feetech STS/SCS bus)";
  } else if (id == "1a86:55d4") {
    h = "a CH9102 USB-serial chip (ESP32 boards, some servo-bus adapters)";
  } else if (id == "10c4:ea60") {
    h = "a CP210x USB-serial chip (clone boards, ESP32 boards, some adapters)";
  } else if (id == "0403:6014") {
    bus = true;
    h = "an FTDI FT232H: probably a Robotis U2D2 (Dynamixel bus adapter)";
  } else if (id == "0403:6001") {
    h = "an FTDI FT232R (older Arduinos, FTDI cables, the Robotis USB2Dynamixel)";
  } else if (vid == "0403") {
    h = "an FTDI USB-serial chip";
  } else if (id == "067b:2303") {
    h = "a Prolific PL2303 USB-serial cable";
  } else if (contains(product, "arduino")) {
    h = "an Arduino-compatible board (" + product + ")";
  }
  if (bus_adapter) *bus_adapter = bus;
  return h;
}

std::vector<SerialPort> list_serial_ports(const PortRoots& roots) {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(roots.dev, ec)) {
    const std::string n = e.path().filename().string();
    if (n.rfind("ttyUSB", 0) == 0 || n.rfind("ttyACM", 0) == 0) names.push_back(n);
  }
  std::sort(names.begin(), names.end());
  std::vector<SerialPort> out;
  for (const auto& n : names) out.push_back(describe((fs::path(roots.dev) / n).string(), n, roots));
  return out;
}

SerialPort describe_port(const std::string& device, const PortRoots& roots) {
  // A tty's own name (sysfs has class/tty/NAME), else a by-id name or another link: the sysfs
  // facts are then the target's.
  std::string name = fs::path(device).filename().string();
  std::error_code ec;
  if (!fs::exists(fs::path(roots.sys) / "class" / "tty" / name, ec)) {
    if (const std::string c = canonical_or_empty(device); !c.empty()) name = fs::path(c).filename().string();
  }
  return describe(device, name, roots);
}

std::string describe_line(const SerialPort& p) {
  std::string s = p.device + ": " + (p.hint.empty() ? (p.vendor_id.empty() ? "not a USB device" : "an unknown USB device") : p.hint);
  if (!p.vendor_id.empty()) {
    s += fmt::format("\n  usb {}:{}", p.vendor_id, p.product_id);
    if (!p.manufacturer.empty()) s += " \"" + p.manufacturer + "\"";
    if (!p.product.empty()) s += " \"" + p.product + "\"";
    if (!p.serial.empty()) s += " serial " + p.serial;
  }
  if (!p.driver.empty()) s += (p.vendor_id.empty() ? "\n  " : ", ") + std::string("driver ") + p.driver;
  for (const auto& b : p.by_id) s += "\n  also " + b;
  s += "\n  access: " + (p.can_open ? std::string("ok (this user may read and write it)") : p.permission);
  if (!p.users.empty()) {
    s += "\n  in use by:";
    for (const auto& u : p.users) s += fmt::format(" pid {} ({})", u.pid, u.name);
    s += " (close it there first: one program at a time on a serial port)";
  }
  return s;
}

std::string dialout_hint(const std::string& device) {
  (void)device;
  return "serial ports belong to group 'dialout': join it with `sudo usermod -aG dialout $USER`, then log out and back in; "
         "or install the .deb, whose udev rule (lib/udev/rules.d/60-telearm.rules) gives the logged-in user its boards";
}

}  // namespace telearm::cli
