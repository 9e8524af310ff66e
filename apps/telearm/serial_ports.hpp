// Serial ports as the kernel shows them (used by `telearm ports`, `flash` and `doctor`):
// /dev/ttyUSB* and /dev/ttyACM* (and their /dev/serial/by-id names), each with what sysfs says
// of its USB device (vendor:product, strings, driver), a guess of the board or adapter behind
// it, whether this user may open it, and which processes already have it open.
// Nothing here opens a port: opening an Arduino's port resets the board (DTR).
#pragma once

#include <sys/types.h>

#include <string>
#include <vector>

namespace telearm::cli {

struct PortRoots {
  std::string sys = "/sys";    // a fake tree in tests (--sysfs-root, $TELEARM_SYSFS_ROOT)
  std::string dev = "/dev";    // likewise (--dev-root, $TELEARM_DEV_ROOT)
  std::string proc = "/proc";  // who has a port open
};

/// The roots from $TELEARM_SYSFS_ROOT and $TELEARM_DEV_ROOT where set.
PortRoots port_roots_from_env();

struct PortUser {
  pid_t pid = 0;
  std::string name;  // /proc/PID/comm
};

struct SerialPort {
  std::string device;                 // /dev/ttyACM0 (under the dev root)
  std::vector<std::string> by_id;     // /dev/serial/by-id/... names that point at it
  std::string vendor_id, product_id;  // "2341", "0043" (lower-case hex; empty when not USB)
  std::string manufacturer, product, serial;
  std::string driver;                 // cdc_acm, ftdi_sio, ch341, cp210x, ...
  std::string hint;                   // "Arduino Uno R3 (ATmega16U2)", ...
  bool bus_adapter = false;           // the hint is a servo-bus adapter (Feetech / Dynamixel)
  bool exists = true;                 // the device node is there
  bool can_open = false;              // read and write for this user (access(2); nothing is opened)
  std::string permission;             // why not, and how to fix it (empty when can_open)
  std::vector<PortUser> users;        // processes that have it open (those /proc lets us see)
};

/// The likely board or adapter for a USB vendor:product (lower-case hex) and its product string;
/// empty when unknown. `bus_adapter` is set for Feetech/Waveshare/Dynamixel bus adapters.
std::string usb_hint(const std::string& vid, const std::string& pid, const std::string& product, bool* bus_adapter = nullptr);

/// Every ttyUSB*/ttyACM* under the dev root, sorted by name, with what is known of each.
std::vector<SerialPort> list_serial_ports(const PortRoots& roots);

/// One named device (any tty: a pty too): exists, permissions, users, and sysfs facts if any.
SerialPort describe_port(const std::string& device, const PortRoots& roots);

/// "ttyACM0 (/dev/serial/by-id/usb-Arduino...): Arduino Uno R3 ... [2341:0043, cdc_acm]; ok" etc.
std::string describe_line(const SerialPort& p);

/// The fix for a port this user may not open: the dialout group and how to join it.
std::string dialout_hint(const std::string& device);

}  // namespace telearm::cli
