// `telearm ports`, `telearm flash` and `telearm doctor` as real subprocesses: ports against a
// sysfs and /dev tree made here (what the kernel shows for an Uno, a U2D2, a CH340 clone) and
// against a real pty; flash up to the avrdude command line, and through a stand-in avrdude (no
// hardware here) to the IDENTIFY check against the real firmware in telearm-avrsim; doctor in
// this build tree and with the UI, the web port and a serial port broken.
#include "process_helpers.hpp"
#include "run_command.hpp"

#include <grp.h>
#include <sys/stat.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace telearm::testing {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace std::chrono_literals;

fs::path temp_dir(const std::string& tag) {
  static int counter = 0;
  const fs::path d = fs::temp_directory_path() / ("telearm_devtools_" + std::to_string(::getpid()) + "_" + tag + "_" + std::to_string(counter++));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::string cli() { return TELEARM_CLI; }

// One USB device in the fake sysfs, as the kernel lays it out (drivers/usb/core/sysfs.c,
// drivers/tty): the USB device directory holds idVendor & co; its interface 1-N:1.0 is bound to
// the driver; a cdc_acm tty is the interface's, a usb-serial tty sits in its own port device.
struct FakeUsb {
  std::string tty, vid, pid, manufacturer, product, serial, driver;
  bool usb_serial = false;  // ttyUSB: the tty's device is a usb-serial port below the interface
};

void add_fake_usb(const fs::path& sys, int n, const FakeUsb& u) {
  const fs::path usb = sys / "devices/pci0000:00/0000:00:14.0/usb1" / ("1-" + std::to_string(n));
  const fs::path intf = usb / ("1-" + std::to_string(n) + ":1.0");
  write_file(usb / "idVendor", u.vid + "\n");
  write_file(usb / "idProduct", u.pid + "\n");
  if (!u.manufacturer.empty()) write_file(usb / "manufacturer", u.manufacturer + "\n");
  write_file(usb / "product", u.product + "\n");
  if (!u.serial.empty()) write_file(usb / "serial", u.serial + "\n");
  const fs::path drv = sys / (u.usb_serial ? "bus/usb-serial/drivers" : "bus/usb/drivers") / u.driver;
  fs::create_directories(drv);
  const fs::path dev = u.usb_serial ? intf / u.tty : intf;
  fs::create_directories(dev / "tty" / u.tty);
  fs::create_symlink(drv, dev / "driver");
  fs::create_directories(sys / "class/tty" / u.tty);
  fs::create_symlink(dev, sys / "class/tty" / u.tty / "device");
}

struct FakeTree {
  fs::path root, sys, dev;
  std::string roots_args() const { return " --sysfs-root " + sys.string() + " --dev-root " + dev.string(); }
};

FakeTree make_fake_tree() {
  FakeTree t;
  t.root = temp_dir("tree");
  t.sys = t.root / "sys";
  t.dev = t.root / "dev";
  add_fake_usb(t.sys, 1, {"ttyACM0", "2341", "0043", "Arduino (www.arduino.cc)", "Arduino Uno", "85736323838351F0E1A1", "cdc_acm"});
  add_fake_usb(t.sys, 2, {"ttyUSB0", "0403", "6014", "FTDI", "USB <-> Serial Converter", "FT4TFVXY", "ftdi_sio", true});
  add_fake_usb(t.sys, 3, {"ttyUSB1", "1A86", "7523", "", "USB2.0-Serial", "", "ch341", true});
  // Device nodes (regular files stand in: nothing opens them); ttyACM1 has no sysfs entry,
  // tty0 and ttyS0 are not USB serial ports.
  for (const char* n : {"ttyACM0", "ttyUSB0", "ttyUSB1", "ttyACM1", "tty0", "ttyS0"}) write_file(t.dev / n, "");
  fs::create_directories(t.dev / "serial/by-id");
  fs::create_symlink("../../ttyACM0", t.dev / "serial/by-id/usb-Arduino__www.arduino.cc__0043_85736323838351F0E1A1-if00");
  return t;
}

json ports_json(const std::string& args, CommandResult* raw = nullptr) {
  const auto r = run_command("ports --json" + args);
  if (raw) *raw = r;
  EXPECT_EQ(r.exit_code, 0) << r.err;
  return json::parse(r.out);
}

TEST(PortsCli, ListsTheUsbSerialPortsOfAFakeSysfsWithWhatIsOnThem) {
  const FakeTree t = make_fake_tree();
  const json j = ports_json(t.roots_args());
  ASSERT_EQ(j.size(), 4u) << j.dump(2);  // ttyACM0, ttyACM1, ttyUSB0, ttyUSB1: not tty0, ttyS0
  EXPECT_EQ(j[0]["device"], (t.dev / "ttyACM0").string());
  EXPECT_EQ(j[1]["device"], (t.dev / "ttyACM1").string());
  EXPECT_EQ(j[2]["device"], (t.dev / "ttyUSB0").string());
  EXPECT_EQ(j[3]["device"], (t.dev / "ttyUSB1").string());

  const json& uno = j[0];
  EXPECT_EQ(uno["vendor_id"], "2341");
  EXPECT_EQ(uno["product_id"], "0043");
  EXPECT_EQ(uno["product"], "Arduino Uno");
  EXPECT_EQ(uno["serial"], "85736323838351F0E1A1");
  EXPECT_EQ(uno["driver"], "cdc_acm");
  EXPECT_NE(uno["hint"].get<std::string>().find("Arduino Uno R3"), std::string::npos) << uno["hint"];
  EXPECT_FALSE(uno["bus_adapter"].get<bool>());
  ASSERT_EQ(uno["by_id"].size(), 1u);
  EXPECT_EQ(uno["by_id"][0], (t.dev / "serial/by-id/usb-Arduino__www.arduino.cc__0043_85736323838351F0E1A1-if00").string());
  EXPECT_TRUE(uno["can_open"].get<bool>()) << uno["permission"];

  EXPECT_EQ(j[1]["vendor_id"], "");  // no sysfs entry
  EXPECT_EQ(j[1]["hint"], "");

  const json& u2d2 = j[2];
  EXPECT_EQ(u2d2["driver"], "ftdi_sio");  // the usb-serial port's driver, two levels below the USB device
  EXPECT_EQ(u2d2["vendor_id"], "0403");
  EXPECT_TRUE(u2d2["bus_adapter"].get<bool>());
  EXPECT_NE(u2d2["hint"].get<std::string>().find("U2D2"), std::string::npos) << u2d2["hint"];

  const json& ch340 = j[3];
  EXPECT_EQ(ch340["vendor_id"], "1a86");  // upper-case in sysfs here: compared in lower case
  EXPECT_EQ(ch340["driver"], "ch341");
  EXPECT_NE(ch340["hint"].get<std::string>().find("CH340"), std::string::npos) << ch340["hint"];

  // The text form: one block per port, the same facts.
  const auto text = run_command("ports" + t.roots_args());
  ASSERT_EQ(text.exit_code, 0) << text.err;
  EXPECT_NE(text.out.find(t.dev.string() + "/ttyACM0: an Arduino Uno R3"), std::string::npos) << text.out;
  EXPECT_NE(text.out.find("usb 2341:0043 \"Arduino (www.arduino.cc)\" \"Arduino Uno\" serial 85736323838351F0E1A1, driver cdc_acm"),
            std::string::npos)
      << text.out;
  EXPECT_NE(text.out.find("also " + t.dev.string() + "/serial/by-id/usb-Arduino"), std::string::npos) << text.out;
  fs::remove_all(t.root);
}

TEST(PortsCli, TheEnvironmentNamesTheRootsToo) {
  const FakeTree t = make_fake_tree();
  const auto r = run_command_env("TELEARM_SYSFS_ROOT=" + t.sys.string() + " TELEARM_DEV_ROOT=" + t.dev.string() + " ", cli() + " ports --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(json::parse(r.out).size(), 4u);
  fs::remove_all(t.root);
}

TEST(PortsCli, NoPortsSaysWhatToCheck) {
  const fs::path d = temp_dir("empty");
  fs::create_directories(d / "sys");
  fs::create_directories(d / "dev");
  const auto r = run_command("ports --sysfs-root " + (d / "sys").string() + " --dev-root " + (d / "dev").string());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("no serial ports"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("plug the board in"), std::string::npos) << r.out;
  const auto bad = run_command("ports --sysfs-root " + (d / "nonexistent").string());
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("--sysfs-root: expected a directory, got '" + (d / "nonexistent").string() + "'"), std::string::npos) << bad.err;
  fs::remove_all(d);
}

TEST(PortsCli, ARealPtyIsThereOpenableAndInUseByUs) {
  Pty pty;  // this test process holds its slave open
  CommandResult raw;
  const json j = ports_json(" " + pty.path(), &raw);
  ASSERT_EQ(j.size(), 1u) << raw.out;
  EXPECT_EQ(j[0]["device"], pty.path());
  EXPECT_TRUE(j[0]["exists"].get<bool>());
  EXPECT_TRUE(j[0]["can_open"].get<bool>()) << j[0]["permission"];
  EXPECT_EQ(j[0]["vendor_id"], "");
  bool us = false;
  for (const json& u : j[0]["users"]) us = us || u["pid"] == ::getpid();
  EXPECT_TRUE(us) << j[0]["users"].dump() << " (expected pid " << ::getpid() << ")";
  pty.close_slave();
  const json after = ports_json(" " + pty.path());
  for (const json& u : after[0]["users"]) EXPECT_NE(u["pid"], ::getpid());
}

TEST(PortsCli, AMissingDeviceIsAnError) {
  const auto r = run_command("ports /dev/ttyACM97");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.out.find("/dev/ttyACM97 does not exist"), std::string::npos) << r.out;
}

// A port the user may not open: as root, run telearm as nobody (setpriv) on a dialout-group
// node; as another user, a node with no permissions at all.
TEST(PortsCli, APortThisUserMayNotOpenGetsTheDialoutHint) {
  const FakeTree t = make_fake_tree();
  fs::permissions(t.root, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec | fs::perms::others_read | fs::perms::others_exec);
  const fs::path node = t.dev / "ttyACM0";
  std::string prefix;
  if (::geteuid() == 0) {
    if (std::system("command -v setpriv >/dev/null 2>&1") != 0) GTEST_SKIP() << "setpriv (util-linux) not installed";
    const group* dialout = getgrnam("dialout");
    if (!dialout) GTEST_SKIP() << "no dialout group on this system";
    ASSERT_EQ(::chown(node.c_str(), 0, dialout->gr_gid), 0);
    ASSERT_EQ(::chmod(node.c_str(), 0660), 0);
    // nobody must still reach the binary: the build tree is readable (checked, not assumed)
    if (std::system(("setpriv --reuid=65534 --regid=65534 --clear-groups " + cli() + " --version >/dev/null 2>&1").c_str()) != 0)
      GTEST_SKIP() << "nobody cannot run " << cli();
    prefix = "setpriv --reuid=65534 --regid=65534 --clear-groups ";
  } else {
    ASSERT_EQ(::chmod(node.c_str(), 0), 0);
  }
  const auto r = run_command_env(prefix, cli() + " ports --json" + t.roots_args());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  ASSERT_EQ(j.size(), 4u);
  EXPECT_FALSE(j[0]["can_open"].get<bool>());
  const std::string why = j[0]["permission"];
  EXPECT_NE(why.find("no read/write permission on " + node.string()), std::string::npos) << why;
  if (!prefix.empty()) {
    EXPECT_NE(why.find("group dialout"), std::string::npos) << why;
    EXPECT_NE(why.find("sudo usermod -aG dialout $USER"), std::string::npos) << why;
  }
  EXPECT_TRUE(j[2]["can_open"].get<bool>() || !prefix.empty());  // the others keep their mode
  fs::remove_all(t.root);
}

// Intel HEX records for `bytes` from address 0, 16 a line, with their checksums.
std::string intel_hex(const std::string& bytes) {
  std::string out;
  char buf[32];
  for (std::size_t at = 0; at < bytes.size(); at += 16) {
    const std::size_t n = std::min<std::size_t>(16, bytes.size() - at);
    unsigned sum = static_cast<unsigned>(n) + ((at >> 8) & 0xff) + (at & 0xff);
    std::snprintf(buf, sizeof buf, ":%02X%04X00", static_cast<unsigned>(n), static_cast<unsigned>(at));
    out += buf;
    for (std::size_t i = 0; i < n; ++i) {
      const auto b = static_cast<unsigned char>(bytes[at + i]);
      sum += b;
      std::snprintf(buf, sizeof buf, "%02X", b);
      out += buf;
    }
    std::snprintf(buf, sizeof buf, "%02X\n", (0x100 - (sum & 0xff)) & 0xff);
    out += buf;
  }
  return out + ":00000001FF\n";
}

const std::string kOurImage = std::string("\x0c\x94\x34\x00 some code ", 15) + "telearm-fw" + std::string(40, '\x55');

TEST(FlashCli, DryRunChecksTheImageAndThePortAndPrintsTheAvrdudeCommand) {
  const fs::path d = temp_dir("flash");
  write_file(d / "ours.hex", intel_hex(kOurImage));
  Pty pty;
  pty.close_slave();  // nobody has it open (flash refuses a port in use)
  const auto r = run_command("flash --dry-run --port " + pty.path() + " --hex " + (d / "ours.hex").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, "avrdude -p atmega328p -c arduino -P " + pty.path() + " -b 115200 -D -U flash:w:" + (d / "ours.hex").string() + ":i\n");
  EXPECT_NE(r.err.find("telearm firmware, " + std::to_string(kOurImage.size()) + " bytes"), std::string::npos) << r.err;
  const auto slow = run_command("flash --dry-run --baud 57600 --port " + pty.path() + " --hex " + (d / "ours.hex").string());
  EXPECT_NE(slow.out.find(" -b 57600 "), std::string::npos) << slow.out;
  fs::remove_all(d);
}

#ifdef TELEARM_TEST_FIRMWARE_HEX
TEST(FlashCli, TheBuiltFirmwareIsAcceptedByDefault) {
  Pty pty;
  pty.close_slave();  // nobody has it open (flash refuses a port in use)
  const auto r = run_command("flash --dry-run --port " + pty.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find(":w:" + std::string(TELEARM_TEST_FIRMWARE_HEX) + ":i"), std::string::npos) << r.out;
}
#endif

TEST(FlashCli, AMissingOrWrongPortIsRefusedClearly) {
  const fs::path d = temp_dir("flash_port");
  write_file(d / "ours.hex", intel_hex(kOurImage));
  const std::string hex = " --hex " + (d / "ours.hex").string();
  const auto missing = run_command("flash --dry-run --port /dev/ttyACM97" + hex);
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_EQ(missing.out, "");  // no command printed
  EXPECT_NE(missing.err.find("--port: /dev/ttyACM97 does not exist"), std::string::npos) << missing.err;
  EXPECT_NE(missing.err.find("is the board plugged in?"), std::string::npos) << missing.err;

  const auto file = run_command("flash --dry-run --port " + (d / "ours.hex").string() + hex);
  EXPECT_EQ(file.exit_code, 1);
  EXPECT_NE(file.err.find("expected a serial device"), std::string::npos) << file.err;

  // No --port: the fake tree's one board-like port... and with two, a request to choose.
  const FakeTree t = make_fake_tree();
  const auto several = run_command("flash --dry-run" + hex + t.roots_args());
  EXPECT_EQ(several.exit_code, 1);
  EXPECT_NE(several.err.find("several serial ports"), std::string::npos) << several.err;
  EXPECT_NE(several.err.find("--port DEV"), std::string::npos) << several.err;
  fs::create_directories(d / "nodev");
  const auto none = run_command("flash --dry-run" + hex + " --sysfs-root " + t.sys.string() + " --dev-root " + (d / "nodev").string());
  EXPECT_EQ(none.exit_code, 1);
  EXPECT_NE(none.err.find("no serial port found"), std::string::npos) << none.err;
  fs::remove_all(t.root);
  fs::remove_all(d);
}

TEST(FlashCli, AnImageThatIsNotOursOrIsDamagedIsRefused) {
  const fs::path d = temp_dir("flash_hex");
  Pty pty;
  pty.close_slave();  // nobody has it open (flash refuses a port in use)
  const std::string port = " --dry-run --port " + pty.path();
  write_file(d / "blink.hex", intel_hex(std::string(200, '\x0c')));
  const auto foreign = run_command("flash --hex " + (d / "blink.hex").string() + port);
  EXPECT_EQ(foreign.exit_code, 2);
  EXPECT_NE(foreign.err.find("not telearm's firmware: its 200 bytes do not contain the device name 'telearm-fw'"), std::string::npos)
      << foreign.err;

  std::string damaged = intel_hex(kOurImage);
  damaged[damaged.find('\n') + 12] ^= 1;  // a data digit of line 2: its checksum no longer fits
  write_file(d / "damaged.hex", damaged);
  const auto bad_sum = run_command("flash --hex " + (d / "damaged.hex").string() + port);
  EXPECT_EQ(bad_sum.exit_code, 2);
  EXPECT_NE(bad_sum.err.find("line 2: checksum mismatch"), std::string::npos) << bad_sum.err;

  std::string truncated = intel_hex(kOurImage);
  truncated.resize(truncated.rfind(":00000001FF"));
  write_file(d / "truncated.hex", truncated);
  const auto cut = run_command("flash --hex " + (d / "truncated.hex").string() + port);
  EXPECT_EQ(cut.exit_code, 2);
  EXPECT_NE(cut.err.find("expected an end-of-file record"), std::string::npos) << cut.err;

  write_file(d / "elf.hex", "\x7f" "ELF\x01\x01\x01");
  const auto elf = run_command("flash --hex " + (d / "elf.hex").string() + port);
  EXPECT_EQ(elf.exit_code, 2);
  EXPECT_NE(elf.err.find("line 1: expected a record starting with ':'"), std::string::npos) << elf.err;

  const auto none = run_command("flash --hex " + (d / "nothing.hex").string() + port);
  EXPECT_EQ(none.exit_code, 2);
  EXPECT_NE(none.err.find("--hex: cannot read '" + (d / "nothing.hex").string() + "'"), std::string::npos) << none.err;
  fs::remove_all(d);
}

TEST(FlashCli, APortInUseIsNotFlashed) {
  const fs::path d = temp_dir("flash_busy");
  write_file(d / "ours.hex", intel_hex(kOurImage));
  Pty pty;  // this process holds the slave open, as a serial monitor would
  const auto r = run_command("flash --dry-run --hex " + (d / "ours.hex").string() + " --port " + pty.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("--port " + pty.path() + ": in use by pid " + std::to_string(::getpid())), std::string::npos) << r.err;
  EXPECT_EQ(r.out, "");
  fs::remove_all(d);
}

TEST(FlashCli, ABusAdapterIsNotFlashedWithoutForce) {
  const FakeTree t = make_fake_tree();
  const fs::path d = temp_dir("flash_bus");
  write_file(d / "ours.hex", intel_hex(kOurImage));
  // flash wants a character device: a real pty, linked into the fake /dev as the U2D2's ttyUSB0
  // (the sysfs facts are ttyUSB0's).
  Pty pty;
  pty.close_slave();  // nobody has it open (flash refuses a port in use)
  fs::remove(t.dev / "ttyUSB0");
  fs::create_symlink(pty.path(), t.dev / "ttyUSB0");
  const std::string args = " --dry-run --hex " + (d / "ours.hex").string() + " --port " + (t.dev / "ttyUSB0").string() + t.roots_args();
  const auto refused = run_command("flash" + args);
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_NE(refused.err.find("looks like an FTDI FT232H: probably a Robotis U2D2"), std::string::npos) << refused.err;
  EXPECT_NE(refused.err.find("--force"), std::string::npos) << refused.err;
  fs::remove_all(t.root);
  fs::remove_all(d);
}

#ifdef TELEARM_TEST_FULL_TREE
// The write itself needs a board; the stand-in avrdude records its arguments and succeeds (or
// fails), and the IDENTIFY check that follows talks to the real firmware in telearm-avrsim.
struct Simulator {
  fs::path dir = temp_dir("avrsim");
  Background proc{std::string(TELEARM_TEST_AVRSIM) + " --elf " + TELEARM_TEST_FIRMWARE_ELF, (dir / "stderr.txt").string()};
  std::string pty;
  Simulator() {
    const std::string ready = proc.read_line(30s);  // {"event":"ready","pty":"/dev/pts/N",...}
    const json j = json::parse(ready.empty() ? "{}" : ready);
    pty = j.value("pty", "");
  }
  ~Simulator() {
    proc.stop();
    fs::remove_all(dir);
  }
};

std::string fake_avrdude(const fs::path& dir, int exit_code) {
  const fs::path p = dir / "avrdude";
  write_file(p, "#!/bin/sh\nprintf '%s\\n' \"$@\" > " + (dir / "args.txt").string() + "\necho 'avrdude: 1234 bytes of flash verified'\nexit " +
                    std::to_string(exit_code) + "\n");
  fs::permissions(p, fs::perms::owner_all);
  return p.string();
}

TEST(FlashCli, AfterTheWriteTheBoardMustAnswerIdentifyAsTelearmFirmware) {
  Simulator sim;
  ASSERT_FALSE(sim.pty.empty()) << "telearm-avrsim printed no ready line";
  const fs::path d = temp_dir("flash_identify");
  const std::string avrdude = fake_avrdude(d, 0);
  const auto r = run_command("flash --port " + sim.pty + " --avrdude " + avrdude + " --identify-timeout-s 30");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("the board answers IDENTIFY: telearm-fw 0.1.0, protocol 1"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("bytes of flash verified"), std::string::npos) << r.err;  // avrdude's output is passed on
  EXPECT_EQ(slurp(d / "args.txt"), "-p\natmega328p\n-c\narduino\n-P\n" + sim.pty + "\n-b\n115200\n-D\n-U\nflash:w:" +
                                       std::string(TELEARM_TEST_FIRMWARE_HEX) + ":i\n");
  fs::remove_all(d);
}

TEST(FlashCli, AFailedWriteOrASilentBoardIsReported) {
  const fs::path d = temp_dir("flash_fail");
  Pty pty;
  pty.close_slave();  // nobody has it open (flash refuses a port in use)
  const auto failed = run_command("flash --port " + pty.path() + " --avrdude " + fake_avrdude(d, 1));
  EXPECT_EQ(failed.exit_code, 1);
  EXPECT_NE(failed.err.find("avrdude failed (exit 1)"), std::string::npos) << failed.err;
  EXPECT_NE(failed.err.find("'not in sync' usually means the wrong port, board or --baud"), std::string::npos) << failed.err;
  // nothing answers on this pty
  const auto silent = run_command("flash --port " + pty.path() + " --avrdude " + fake_avrdude(d, 0) + " --identify-timeout-s 1");
  EXPECT_EQ(silent.exit_code, 1);
  EXPECT_NE(silent.err.find("but the board does not answer IDENTIFY on " + pty.path()), std::string::npos) << silent.err;
  const auto no_avrdude = run_command("flash --port " + pty.path() + " --avrdude " + (d / "no-such-avrdude").string());
  EXPECT_EQ(no_avrdude.exit_code, 1);
  EXPECT_NE(no_avrdude.err.find("avrdude not found"), std::string::npos) << no_avrdude.err;
  EXPECT_NE(no_avrdude.err.find("apt-get install avrdude"), std::string::npos) << no_avrdude.err;
  fs::remove_all(d);
}

// doctor ---------------------------------------------------------------------------------------
struct DoctorRun {
  CommandResult r;
  std::vector<std::string> lines;
  std::string line_for(const std::string& start) const {
    for (const auto& l : lines)
      if (l.find(start) != std::string::npos) return l;
    return "";
  }
};

DoctorRun doctor(const std::string& env, const std::string& args) {
  const fs::path d = temp_dir("doctor");
  fs::create_directories(d / "sys");
  fs::create_directories(d / "dev");
  DoctorRun run;
  run.r = run_command_env("XDG_DATA_HOME=" + (d / "data").string() + " " + env + " ",
                          cli() + " doctor --sysfs-root " + (d / "sys").string() + " --dev-root " + (d / "dev").string() + " " + args);
  std::istringstream in(run.r.out);
  for (std::string l; std::getline(in, l);) run.lines.push_back(l);
  if (run.lines.empty()) run.lines.push_back("(no output; stderr: " + run.r.err + ")");
  fs::remove_all(d);
  return run;
}

TEST(DoctorCli, ThisBuildTreeIsReady) {
  const DoctorRun d = doctor("", "--port " + std::to_string(free_tcp_port()));
  ASSERT_EQ(d.r.exit_code, 0) << d.r.out << d.r.err;
  EXPECT_EQ(d.line_for("UI:").rfind("ok    UI: " + std::string(TELEARM_TEST_WEB_DIR) + " (build tree)", 0), 0u) << d.r.out;
  EXPECT_EQ(d.line_for("firmware ELF:"), "ok    firmware ELF: " + std::string(TELEARM_TEST_FIRMWARE_ELF) + " (build tree)") << d.r.out;
  EXPECT_EQ(d.line_for("telearm-avrsim:"), "ok    telearm-avrsim: " + std::string(TELEARM_TEST_AVRSIM) + " (build tree) runs the firmware in simavr")
      << d.r.out;
  EXPECT_EQ(d.line_for("models:").rfind("ok    models:", 0), 0u) << d.r.out;
  EXPECT_EQ(d.line_for("web port:").rfind("ok    web port:", 0), 0u) << d.r.out;
  EXPECT_NE(d.line_for("serial ports: none").find("fine for the simulated arm"), std::string::npos) << d.r.out;
  EXPECT_EQ(d.lines.back().rfind("doctor: ready for telearm run", 0), 0u) << d.r.out;
}

TEST(DoctorCli, AUiDirWithoutTheBuiltUiFailsWithTheFix) {
  const DoctorRun env = doctor("TELEARM_WEB_DIR=/nonexistent/dist", "--port " + std::to_string(free_tcp_port()));
  EXPECT_EQ(env.r.exit_code, 1) << env.r.out;
  EXPECT_EQ(env.line_for("UI:").rfind("FAIL  UI: /nonexistent/dist from $TELEARM_WEB_DIR has no index.html: point it at a built UI", 0), 0u)
      << env.r.out;
  EXPECT_EQ(env.lines.back().rfind("doctor: 1 problem to fix before telearm run works (", 0), 0u) << env.r.out;
  const fs::path empty = temp_dir("noweb");
  const DoctorRun opt = doctor("", "--web-dir " + empty.string() + " --port " + std::to_string(free_tcp_port()));
  EXPECT_EQ(opt.r.exit_code, 1) << opt.r.out;
  EXPECT_EQ(opt.line_for("UI:").rfind("FAIL  UI: " + empty.string() + " from --web-dir has no index.html", 0), 0u) << opt.r.out;
  fs::remove_all(empty);
}

TEST(DoctorCli, AMissingSimulatorOrFirmwareFails) {
  const DoctorRun d = doctor("TELEARM_AVRSIM=/bin/false", "--port " + std::to_string(free_tcp_port()));
  EXPECT_EQ(d.r.exit_code, 1) << d.r.out;
  EXPECT_EQ(d.line_for("telearm-avrsim:").rfind("FAIL  telearm-avrsim: /bin/false ($TELEARM_AVRSIM) does not run the firmware (exit 1)", 0), 0u)
      << d.r.out;
  const DoctorRun fw = doctor("TELEARM_FIRMWARE_ELF=/nonexistent.elf", "--port " + std::to_string(free_tcp_port()));
  EXPECT_EQ(fw.r.exit_code, 1) << fw.r.out;
  EXPECT_EQ(fw.line_for("firmware ELF:").rfind("FAIL  firmware ELF: not found (/nonexistent.elf from $TELEARM_FIRMWARE_ELF)", 0), 0u) << fw.r.out;
}

TEST(DoctorCli, OverSshTheLoopbackLinkGetsTheForwardingHint) {
  const unsigned short port = free_tcp_port();
  const DoctorRun local = doctor("SSH_CONNECTION=", "--port " + std::to_string(port));
  EXPECT_EQ(local.line_for("browser:").rfind("ok    browser:", 0), 0u) << local.r.out;
  // Addresses from the documentation range: only a string here, nothing is sent anywhere.
  const DoctorRun ssh = doctor("SSH_CONNECTION='192.0.2.10 50000 192.0.2.20 22'", "--port " + std::to_string(port));
  EXPECT_EQ(ssh.r.exit_code, 0) << ssh.r.out;  // a warning: the station itself is fine
  EXPECT_EQ(ssh.line_for("browser:").rfind("warn  browser: this shell came over SSH", 0), 0u) << ssh.r.out;
  EXPECT_NE(ssh.line_for("browser:").find("ssh -L " + std::to_string(port) + ":127.0.0.1:" + std::to_string(port)), std::string::npos) << ssh.r.out;
}

TEST(DoctorCli, AWebPortInUseFailsWithTheFix) {
  Listener busy;
  const DoctorRun d = doctor("", "--port " + std::to_string(busy.port()));
  EXPECT_EQ(d.r.exit_code, 1) << d.r.out;
  EXPECT_EQ(d.line_for("web port:").rfind("FAIL  web port: cannot listen on 127.0.0.1:" + std::to_string(busy.port()) + " (Address already in use)", 0), 0u)
      << d.r.out;
  EXPECT_NE(d.line_for("web port:").find("--port N (0: any free port)"), std::string::npos) << d.r.out;
}

TEST(DoctorCli, SerialPortsAreListedAndAPortInUseIsAWarningOnly) {
  const FakeTree t = make_fake_tree();
  Pty pty;  // held open here: in use
  fs::remove(t.dev / "ttyUSB1");
  fs::create_symlink(pty.path(), t.dev / "ttyUSB1");
  const auto r = run_command_env("XDG_DATA_HOME=" + (t.root / "data").string() + " ",
                                 cli() + " doctor --port " + std::to_string(free_tcp_port()) + t.roots_args());
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("ok    serial port " + t.dev.string() + "/ttyACM0 (an Arduino Uno R3"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("warn  serial port " + t.dev.string() + "/ttyUSB1 (a CH340 USB-serial chip"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("in use by pid " + std::to_string(::getpid())), std::string::npos) << r.out;
  fs::remove_all(t.root);
}
#endif  // TELEARM_TEST_FULL_TREE

}  // namespace
}  // namespace telearm::testing
