// robot_backend.cpp — DeviceStatus names and make_backend: spec string -> backend (unconnected).
#include "telearm/station/robot_backend.hpp"

#include <algorithm>
#include <memory>
#include <string>

#include "telearm/link/serial_transport.hpp"
#include "telearm/station/bus_backend.hpp"
#include "telearm/link/simulated_arm.hpp"
#include "telearm/station/session_backend.hpp"
#include "telearm/station/sim_device.hpp"

namespace telearm::station {

const char* to_string(DeviceStatus s) noexcept {
  switch (s) {
    case DeviceStatus::disconnected: return "disconnected";
    case DeviceStatus::disarmed: return "disarmed";
    case DeviceStatus::armed: return "armed";
    case DeviceStatus::link_lost: return "link_lost";
    case DeviceStatus::estop: return "estop";
    case DeviceStatus::incompatible: return "incompatible";
  }
  return "unknown";
}

const char* servo_fault_name(int bit) noexcept {
  static const char* const names[8] = {"voltage", "angle", "overheat", "overcurrent", "bit4", "overload", "bit6", "alert"};
  return bit >= 0 && bit < 8 ? names[bit] : "bit?";
}

std::unique_ptr<RobotBackend> make_sim_backend() {
  return std::make_unique<SessionBackend>("sim (firmware core in-process)", [](std::chrono::milliseconds) {
    auto dev = std::make_shared<SimDevice>();
    SessionDevice d;
    d.open = [raw = dev.get()] { return raw->open_host(); };  // keep_alive below owns it
    d.keep_alive = dev;
    d.description = "sim (firmware core in-process)";
    return d;
  });
}

namespace {
// simavr shares the host's CPU and falls behind wall-clock time on a loaded machine, so replies
// can come later than any real board's: more patience before a retransmit or calling it silent.
link::SessionOptions avrsim_session_options() {
  link::SessionOptions o;
  o.max_tries = 5;
  o.retransmit_floor = std::chrono::milliseconds(60);
  o.silence_timeout = std::chrono::milliseconds(2000);
  return o;
}
}  // namespace

std::unique_ptr<RobotBackend> make_avrsim_backend(const BackendOptions& options) {
  return std::make_unique<SessionBackend>("avrsim (real firmware in simavr)", [options](std::chrono::milliseconds timeout) {
    link::SimulatedArmOptions so;
    so.avrsim_exe = link::find_avrsim_exe(options.self_exe);
    so.firmware_elf = link::find_firmware_elf(options.self_exe);
    if (so.avrsim_exe.empty()) throw BackendError("telearm-avrsim not found (build it, or set TELEARM_AVRSIM)");
    if (so.firmware_elf.empty())
      throw BackendError("firmware ELF not found (build telearm_firmware, or set TELEARM_FIRMWARE_ELF)");
    so.log_path = options.avrsim_log_path;
    so.report_hz = options.avrsim_report_hz;
    so.ready_timeout = std::max(timeout, std::chrono::milliseconds(1000));
    auto arm = std::make_shared<link::SimulatedArm>(so);
    SessionDevice d;
    // Never by path alone: once this child died its pty number may be another simulator's. The
    // factory refuses from then on, so the session stays disconnected (the Station shows
    // LINK_LOST) and last_error() says the simulator exited and the station must be restarted.
    d.open = link::simulated_arm_factory(arm, options.serial_baud);
    d.pid = arm->pid();
    d.description = "avrsim " + arm->pty() + " (" + so.firmware_elf + ")";
    d.keep_alive = arm;
    return d;
  }, avrsim_session_options());
}

std::unique_ptr<RobotBackend> make_serial_backend(const std::string& device, unsigned baud) {
  return std::make_unique<SessionBackend>("serial " + device, [device, baud](std::chrono::milliseconds) {
    // One synchronous open first: a wrong path fails at once with the OS reason, instead of after
    // the session's reconnect loop has retried it for the whole handshake timeout.
    link::SerialTransport(device, baud).close();
    SessionDevice d;
    d.open = link::serial_factory(device, baud);
    d.description = "serial " + device;
    return d;
  });
}

BusBackendOptions bus_backend_options(bus::Protocol protocol, const BackendOptions& options) {
  BusBackendOptions o;
  o.protocol = protocol;
  o.model = options.bus_model;
  o.ids = options.bus_ids;
  if (o.ids.empty()) {
    const int n = std::clamp(options.bus_channels, 1, kBackendChannels);
    for (int i = 1; i <= n; ++i) o.ids.push_back(static_cast<std::uint8_t>(i));
  }
  if (options.bus_center_ticks.size() > o.center_tick.size() || options.bus_dirs.size() > o.dir.size())
    throw BackendError("bus backend: more centre ticks or directions than the " + std::to_string(kBackendChannels) + " channels");
  std::copy(options.bus_center_ticks.begin(), options.bus_center_ticks.end(), o.center_tick.begin());
  std::copy(options.bus_dirs.begin(), options.bus_dirs.end(), o.dir.begin());
  if (options.bus_homing_offsets.size() > o.frame_homing_offset.size() || options.bus_min_ticks.size() > o.min_tick.size() ||
      options.bus_max_ticks.size() > o.max_tick.size())
    throw BackendError("bus backend: more homing offsets or tick ranges than the " + std::to_string(kBackendChannels) + " channels");
  std::copy(options.bus_homing_offsets.begin(), options.bus_homing_offsets.end(), o.frame_homing_offset.begin());
  std::copy(options.bus_min_ticks.begin(), options.bus_min_ticks.end(), o.min_tick.begin());
  std::copy(options.bus_max_ticks.begin(), options.bus_max_ticks.end(), o.max_tick.begin());
  o.pulse_min_us = options.pulse_min_us;
  o.pulse_max_us = options.pulse_max_us;
  return o;
}

std::unique_ptr<RobotBackend> make_backend(const std::string& spec, const BackendOptions& options) {
  auto device_of = [&](const char* prefix) -> std::string {
    const std::string p(prefix);
    if (spec.size() > p.size() && spec.compare(0, p.size(), p) == 0) return spec.substr(p.size());
    return {};
  };
  if (spec == "sim") return make_sim_backend();
  if (spec == "avrsim") return make_avrsim_backend(options);
  if (auto dev = device_of("serial:"); !dev.empty()) return make_serial_backend(dev, options.serial_baud);
  if (auto dev = device_of("legacy:"); !dev.empty()) return make_legacy_backend(dev);
  if (auto dev = device_of("feetech:"); !dev.empty())
    return make_bus_serial_backend(dev, options.bus_baud, bus_backend_options(bus::Protocol::feetech, options));
  if (auto dev = device_of("dynamixel:"); !dev.empty())
    return make_bus_serial_backend(dev, options.bus_baud, bus_backend_options(bus::Protocol::dynamixel, options));
  if (spec == "bussim" || spec == "bussim:feetech")
    return make_bussim_backend(options.self_exe, options.bussim_args, bus_backend_options(bus::Protocol::feetech, options));
  if (spec == "bussim:dynamixel")
    return make_bussim_backend(options.self_exe, options.bussim_args, bus_backend_options(bus::Protocol::dynamixel, options));
  std::string message =
      "robot backend: expected sim, avrsim, serial:DEV, legacy:DEV, feetech:DEV, dynamixel:DEV, bussim or bussim:dynamixel "
      "(e.g. serial:/dev/ttyACM0, feetech:/dev/ttyUSB0), got '";
  message += spec;
  message += "'";
  throw BackendError(message);
}

}  // namespace telearm::station
