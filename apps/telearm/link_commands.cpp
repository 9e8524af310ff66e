// link_commands.cpp — `telearm move` and `telearm link-stats`: drive a servo controller over the
// link (protocol v1 device on a serial port, the real firmware in simavr, or an unmodified
// thesis controller) from the command line.
//
// Servo angle -> pulse: the standard hobby-servo map used by the Arduino Servo library and the
// firmware's default limits, 0..180 deg -> 544..2400 us (pulse = 544 + deg * 1856 / 180, rounded).
// Joint angle -> servo angle (--deg): the calibration (station/calibration.hpp; --calibration
// FILE, default the thesis arm's, derived from its vertical pose) of --model (default
// thesis-5dof: base, shoulder, elbow, wrist pitch, wrist roll); the gripper's servo angle is
// --gripper-servo-deg.
//
// Exit codes: 0 success; 1 the device could not be reached, refused, or did not arrive; 2 bad
// arguments (nothing is sent).
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "commands.hpp"
#include "telearm/link/legacy_thesis_link.hpp"
#include "telearm/model/model_file.hpp"
#include "telearm/station/calibration.hpp"
#include "telearm/link/serial_transport.hpp"
#include "telearm/link/session.hpp"
#include "telearm/link/simulated_arm.hpp"

namespace telearm::cli {
namespace {

namespace proto = telearm::protocol;
using namespace std::chrono_literals;

constexpr const char* kServoNames[6] = {"base", "shoulder", "elbow", "wrist pitch", "wrist roll", "gripper"};
constexpr double kPulseMinUs = 544.0, kPulseMaxUs = 2400.0;  // Servo library / firmware defaults

struct RobotSpec {
  enum class Kind { kSerial, kLegacy, kAvrsim } kind;
  std::string device;
};

RobotSpec parse_robot(const std::string& s) {
  if (s == "avrsim") return {RobotSpec::Kind::kAvrsim, {}};
  if (s.rfind("serial:", 0) == 0 && s.size() > 7) return {RobotSpec::Kind::kSerial, s.substr(7)};
  if (s.rfind("legacy:", 0) == 0 && s.size() > 7) return {RobotSpec::Kind::kLegacy, s.substr(7)};
  throw std::invalid_argument(fmt::format(
      "--robot: expected serial:DEV, legacy:DEV or avrsim, got '{}' (e.g. --robot serial:/dev/ttyACM0)", s));
}

struct LinkOptions {
  std::string robot;
  unsigned baud = 0;  // 0: 115200 for v1, 9600 for legacy
  double avrsim_speed = 1.0;
  std::string avrsim_log;
};

void add_link_options(CLI::App* cmd, LinkOptions& o) {
  cmd->add_option("--robot", o.robot, "serial:DEV (protocol v1), legacy:DEV (thesis controller) or avrsim")->required();
  cmd->add_option("--baud", o.baud, "Baud rate (default 115200; legacy 9600)");
  cmd->add_option("--avrsim-speed", o.avrsim_speed, "avrsim: simulated seconds per wall second (0 = flat out)")
      ->capture_default_str();
  cmd->add_option("--avrsim-log", o.avrsim_log, "avrsim: append the simulator's JSON lines (pulses) to this file");
}

std::string self_exe() {
  char buf[4096];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof buf - 1);
  return n > 0 ? std::string(buf, static_cast<std::size_t>(n)) : std::string();
}

// The connection a command runs over: a v1 session (optionally on a simulator we started).
struct V1Link {
  std::unique_ptr<link::SimulatedArm> sim;  // destroyed after the session (declared first)
  std::unique_ptr<link::Session> session;
};

V1Link open_v1(const RobotSpec& spec, const LinkOptions& o) {
  V1Link l;
  std::string device = spec.device;
  if (spec.kind == RobotSpec::Kind::kAvrsim) {
    if (o.avrsim_speed < 0) throw std::invalid_argument(fmt::format("--avrsim-speed: expected >= 0, got {}", o.avrsim_speed));
    link::SimulatedArmOptions so;
    so.avrsim_exe = link::find_avrsim_exe(self_exe());
    so.firmware_elf = link::find_firmware_elf(self_exe());
    if (so.avrsim_exe.empty()) throw std::runtime_error("--robot avrsim: telearm-avrsim not found (build it, or set TELEARM_AVRSIM)");
    if (so.firmware_elf.empty()) throw std::runtime_error("--robot avrsim: firmware ELF not found (build telearm_firmware, or set TELEARM_FIRMWARE_ELF)");
    so.speed = o.avrsim_speed;
    so.log_path = o.avrsim_log;
    so.report_hz = o.avrsim_log.empty() ? 0 : 50;
    l.sim = std::make_unique<link::SimulatedArm>(so);
    device = l.sim->pty();
  }
  const unsigned baud = o.baud ? o.baud : 115200;
  // One synchronous open first: a wrong path is reported at once instead of after the session's
  // reconnect loop has retried it for the whole handshake timeout.
  link::SerialTransport(device, baud).close();
  l.session = std::make_unique<link::Session>(link::serial_factory(device, baud));
  return l;
}

struct JointMapping {
  std::string model = "thesis-5dof", calibration;
  std::string base_link, tip_link;  // URDF chain selection
  double gripper_servo_deg = 90;
};

// Joint angles through the calibration to six servo angles; every joint must land inside its
// servo's range (the message gives the joint's reachable range).
std::array<double, 6> servo_degrees_from_joints(const std::vector<double>& joint_deg, const JointMapping& m) {
  const RobotModel model = load_model(m.model, {m.base_link, m.tip_link});
  const Calibration cal = load_calibration(m.calibration, model);
  if (static_cast<int>(joint_deg.size()) != model.dof())
    throw std::invalid_argument(fmt::format("--deg: expected {} joint angles for model '{}', got {}", model.dof(), model.name(), joint_deg.size()));
  if (!(m.gripper_servo_deg >= 0 && m.gripper_servo_deg <= 180))
    throw std::invalid_argument(fmt::format("--gripper-servo-deg: expected 0..180, got {}", m.gripper_servo_deg));
  std::array<double, 6> out{};
  out.fill(90);
  if (cal.gripper_channel >= 0) out[static_cast<std::size_t>(cal.gripper_channel)] = m.gripper_servo_deg;
  for (int i = 0; i < model.dof(); ++i) {
    const double q = joint_deg[static_cast<std::size_t>(i)];
    const std::string& name = model.actuated_joint(i).name;
    if (!std::isfinite(q)) throw std::invalid_argument(fmt::format("--deg: joint {} ({}) must be finite, got {}", i + 1, name, q));
    const JointCalibration& j = cal.joints[static_cast<std::size_t>(i)];
    if (j.servo_channel < 0) continue;  // a virtual joint (no servo)
    const double servo = cal.servo_deg(i, q * M_PI / 180);
    if (servo < j.servo_min_deg - 1e-9 || servo > j.servo_max_deg + 1e-9) {
      double lo = 0, hi = 0;
      cal.joint_range_rad(i, lo, hi);
      throw std::invalid_argument(fmt::format("--deg: joint {} ({}) = {} deg maps to servo {:.1f} deg, outside {}..{}; this joint reaches {:.1f}..{:.1f} deg",
                                              i + 1, name, q, servo, j.servo_min_deg, j.servo_max_deg, lo * 180 / M_PI, hi * 180 / M_PI));
    }
    out[static_cast<std::size_t>(j.servo_channel)] = servo;
  }
  return out;
}

std::array<double, 6> servo_degrees(const std::vector<double>& servo_deg, const std::vector<double>& joint_deg, const JointMapping& m) {
  if (servo_deg.empty() == joint_deg.empty())
    throw std::invalid_argument("move: expected exactly one of --servo-deg (six servo angles) or --deg (the model's joint angles)");
  if (!joint_deg.empty()) return servo_degrees_from_joints(joint_deg, m);
  if (servo_deg.size() != 6)
    throw std::invalid_argument(fmt::format("--servo-deg: expected 6 angles (base, shoulder, elbow, wrist pitch, wrist roll, gripper), got {}", servo_deg.size()));
  std::array<double, 6> out{};
  for (std::size_t i = 0; i < 6; ++i) {
    if (!std::isfinite(servo_deg[i])) throw std::invalid_argument(fmt::format("--servo-deg: angle {} must be finite, got {}", i + 1, servo_deg[i]));
    if (servo_deg[i] < 0.0 || servo_deg[i] > 180.0)
      throw std::invalid_argument(fmt::format("--servo-deg: servo {} ({}) expected 0..180 deg, got {}", i + 1, kServoNames[i], servo_deg[i]));
    out[i] = servo_deg[i];
  }
  return out;
}

std::uint16_t pulse_for_degrees(double deg) {
  return static_cast<std::uint16_t>(std::lround(kPulseMinUs + deg * (kPulseMaxUs - kPulseMinUs) / 180.0));
}

// ---- move ---------------------------------------------------------------------------------------

struct MoveOptions {
  LinkOptions link;
  std::vector<double> servo_deg, deg;
  JointMapping mapping;
  double timeout_s = 0;  // 0: from distance and the device's max speed
  bool json = false;
};

void move_legacy(const RobotSpec& spec, const MoveOptions& o, const std::array<double, 6>& deg) {
  link::ServoDegrees whole{};
  for (std::size_t i = 0; i < 6; ++i) whole[i] = static_cast<int>(std::lround(deg[i]));  // the thesis protocol has whole degrees
  std::unique_ptr<link::Transport> t;
  try {
    t = std::make_unique<link::SerialTransport>(spec.device, o.link.baud ? o.link.baud : link::kLegacyBaud);
  } catch (const std::exception& e) {
    fail(e.what());
  }
  link::LegacyThesisLink legacy(std::move(t));
  const link::LegacyResult r = legacy.send_target(whole);
  if (!r.confirmed) fail(r.message);
  legacy.wait_until_idle();  // the controller blocks while sweeping; "arrived" = sweep time elapsed
  if (o.json) {
    std::printf("%s\n", nlohmann::json{{"robot", o.link.robot}, {"protocol", "thesis"}, {"servo_deg", r.sent},
                                      {"tries", r.tries}, {"resend_requested", r.resend_requested}, {"clamped_mask", r.clamped_mask},
                                      {"sweep_s", r.sweep_s}, {"verified", false}}.dump().c_str());
  } else {
    std::printf("moved (thesis protocol, unverified: it has no telemetry): servo_deg %s, sweep %.2f s, %d tr%s\n",
                fmt::format("{}", r.sent).c_str(), r.sweep_s, r.tries, r.tries == 1 ? "y" : "ies");
  }
}

// Opens the v1 link and waits for the handshake; bad arguments propagate as they are, link and
// device failures become the CLI's exit-1 message.
template <typename LinkOptions>
V1Link connect_v1(const RobotSpec& spec, const LinkOptions& link_options, link::DeviceInfo& info) {
  try {
    V1Link l = open_v1(spec, link_options);
    info = l.session->wait_connected(5s);
    return l;
  } catch (const std::invalid_argument&) {
    throw;
  } catch (const std::exception& e) {
    fail(e.what());
  }
}

void move_v1(const RobotSpec& spec, const MoveOptions& o, const std::array<double, 6>& deg) {
  proto::SetTargets st;
  st.count = 6;
  for (std::size_t i = 0; i < 6; ++i) st.target_us[i] = pulse_for_degrees(deg[i]);

  link::DeviceInfo info;
  V1Link l = connect_v1(spec, o.link, info);
  link::Session& s = *l.session;
  proto::DeviceConfig cfg;
  try {
    cfg = s.get_config();
  } catch (const std::exception& e) {
    fail(e.what());
  }
  for (std::size_t i = 0; i < 6; ++i) {
    if (st.target_us[i] < cfg.servo[i].min_us || st.target_us[i] > cfg.servo[i].max_us)
      throw std::invalid_argument(fmt::format("servo {} ({}): {} deg = {} us is outside the device's limits {}..{} us",
                                              i + 1, kServoNames[i], deg[i], st.target_us[i], cfg.servo[i].min_us,
                                              cfg.servo[i].max_us));
  }
  const link::CommandResult armed = s.arm();
  if (!armed.ok()) fail("cannot arm: " + armed.message);

  // Expected time: the slowest servo's distance at its max speed, from where telemetry says it is.
  double expected_s = 0;
  if (auto t = s.telemetry()) {
    for (std::size_t i = 0; i < 6; ++i)
      expected_s = std::max(expected_s, std::abs(double(st.target_us[i]) - t->telemetry.servo[i].current_us) /
                                            cfg.servo[i].max_speed_us_per_s);
  }
  const double timeout_s = o.timeout_s > 0 ? o.timeout_s : expected_s * 1.2 + 2.0;
  const auto sent_at = link::Clock::now();
  const link::CommandResult r = s.set_targets(st);
  if (!r.ok()) {
    s.disarm();
    fail("SET_TARGETS failed: " + r.message);
  }
  link::TelemetrySnapshot last;
  const bool arrived = s.wait_telemetry(
      [&](const proto::Telemetry& t) {
        for (std::size_t i = 0; i < 6; ++i)
          if (t.servo[i].current_us != st.target_us[i] || t.servo[i].commanded_us != st.target_us[i]) return false;
        return true;
      },
      std::chrono::milliseconds(static_cast<long>(timeout_s * 1000)), &last, sent_at);
  const double took_s = std::chrono::duration<double>(link::Clock::now() - sent_at).count();
  const link::CommandResult d = s.disarm();
  if (!arrived) {
    std::string where;
    for (std::size_t i = 0; i < 6; ++i) {
      const auto& sv = last.telemetry.servo[i];
      if (sv.current_us != st.target_us[i])
        where += fmt::format("; servo {} ({}) reached {} us of {} us", i + 1, kServoNames[i], sv.current_us, st.target_us[i]);
    }
    fail(fmt::format("target not reached within {:.1f} s (device {}){}", timeout_s,
                     link::to_string(last.telemetry.state), where));
  }
  if (!d.ok()) fail("arrived, but DISARM failed: " + d.message);
  std::vector<unsigned> pulses(st.target_us, st.target_us + 6);
  if (o.json) {
    std::printf("%s\n", nlohmann::json{{"robot", o.link.robot}, {"device", info.name}, {"servo_deg", deg},
                                      {"pulse_us", pulses}, {"seconds", took_s}, {"verified", true}}.dump().c_str());
  } else {
    std::printf("moved %s: pulse_us %s in %.2f s (telemetry: current == commanded), disarmed\n", info.name.c_str(),
                fmt::format("{}", pulses).c_str(), took_s);
  }
}

void run_move(const MoveOptions& o) {
  const RobotSpec spec = parse_robot(o.link.robot);
  const auto deg = servo_degrees(o.servo_deg, o.deg, o.mapping);
  if (o.timeout_s < 0) throw std::invalid_argument(fmt::format("--timeout-s: expected > 0, got {}", o.timeout_s));
  if (spec.kind == RobotSpec::Kind::kLegacy) move_legacy(spec, o, deg);
  else move_v1(spec, o, deg);
}

// ---- link-stats ---------------------------------------------------------------------------------

struct StatsOptions {
  LinkOptions link;
  double seconds = 2.0;
  double probe_hz = 50.0;
  bool json = false;
};

nlohmann::ordered_json stats_json(const link::LinkStats& s, const link::DeviceInfo& info, double seconds) {
  return {{"device", info.name},
          {"firmware", fmt::format("{}.{}.{}", info.fw_major, info.fw_minor, info.fw_patch)},
          {"protocol_version", info.protocol_version},
          {"seconds", seconds},
          {"host", {{"frames_sent", s.frames_sent}, {"frames_received", s.frames_received}, {"acks", s.acks},
                    {"nacks", s.nacks}, {"retransmits", s.retransmits}, {"timeouts", s.timeouts},
                    {"heartbeats", s.heartbeats}, {"telemetry_frames", s.telemetry_frames},
                    {"crc_errors", s.host_crc_errors}, {"framing_errors", s.host_framing_errors},
                    {"device_frames_missed", s.device_frames_missed}, {"connects", s.connects},
                    {"link_losses", s.link_losses}}},
          {"rtt_ms", {{"samples", s.rtt.samples}, {"min", s.rtt.min_ms}, {"p50", s.rtt.p50_ms},
                      {"p99", s.rtt.p99_ms}, {"max", s.rtt.max_ms}}},
          {"device_counters", {{"good_frames", s.device_good_frames}, {"crc_errors", s.device_crc_errors},
                               {"framing_errors", s.device_framing_errors}, {"overruns", s.device_overruns},
                               {"loop_time_max_us", s.device_loop_time_max_us}, {"uptime_ms", s.device_uptime_ms},
                               {"rx_age_ms", s.device_rx_age_ms}}}};
}

void run_link_stats(const StatsOptions& o) {
  const RobotSpec spec = parse_robot(o.link.robot);
  if (spec.kind == RobotSpec::Kind::kLegacy)
    throw std::invalid_argument("link-stats: the thesis protocol (legacy:) has no acknowledgements or telemetry to measure; "
                                "use serial:DEV or avrsim");
  if (!(o.seconds > 0 && o.seconds <= 3600)) throw std::invalid_argument(fmt::format("--seconds: expected 0 < N <= 3600, got {}", o.seconds));
  if (!(o.probe_hz > 0 && o.probe_hz <= 1000)) throw std::invalid_argument(fmt::format("--probe-hz: expected 0 < f <= 1000, got {}", o.probe_hz));
  link::DeviceInfo info;
  V1Link l = connect_v1(spec, o.link, info);
  // Acknowledged HEARTBEATs at probe_hz: each is an RTT sample and never moves anything.
  const auto period = std::chrono::duration<double>(1.0 / o.probe_hz);
  const auto t0 = link::Clock::now();
  auto next = t0;
  while (link::Clock::now() - t0 < std::chrono::duration<double>(o.seconds)) {
    l.session->heartbeat();
    next += std::chrono::duration_cast<link::Clock::duration>(period);
    std::this_thread::sleep_until(next);
  }
  const auto s = l.session->stats();
  const auto j = stats_json(s, info, o.seconds);
  if (o.json) {
    std::printf("%s\n", j.dump().c_str());
    return;
  }
  fmt::print("device {} (firmware {}, protocol v{}) over {:.1f} s\n", info.name, j["firmware"].get<std::string>(),
             info.protocol_version, o.seconds);
  fmt::print("  host:   sent {}, received {}, acks {}, nacks {}, retransmits {}, timeouts {}, crc errors {}, "
             "framing errors {}, device frames missed {}, link losses {}\n",
             s.frames_sent, s.frames_received, s.acks, s.nacks, s.retransmits, s.timeouts, s.host_crc_errors,
             s.host_framing_errors, s.device_frames_missed, s.link_losses);
  fmt::print("  rtt:    {} samples, min {:.2f} ms, p50 {:.2f} ms, p99 {:.2f} ms, max {:.2f} ms\n", s.rtt.samples,
             s.rtt.min_ms, s.rtt.p50_ms, s.rtt.p99_ms, s.rtt.max_ms);
  fmt::print("  device: good frames {}, crc errors {}, framing errors {}, overruns {}, loop max {} us, uptime {} ms\n",
             s.device_good_frames, s.device_crc_errors, s.device_framing_errors, s.device_overruns,
             s.device_loop_time_max_us, s.device_uptime_ms);
}

}  // namespace

void add_link_commands(CLI::App& app) {
  auto move_opts = std::make_shared<MoveOptions>();
  auto* move = app.add_subcommand("move", "Connect, arm, move the servos to a target, wait until arrived, disarm");
  add_link_options(move, move_opts->link);
  move->add_option("--servo-deg", move_opts->servo_deg, "Six servo angles 0..180 (pulse = 544 + deg * 1856 / 180 us)");
  move->add_option("--deg", move_opts->deg, "The model's joint angles, mapped through the calibration");
  move->add_option("--model", move_opts->mapping.model, std::string("Model for --deg: ") + kModelHelp)->capture_default_str();
  move->add_option("--base", move_opts->mapping.base_link, kBaseHelp);
  move->add_option("--tip", move_opts->mapping.tip_link, kTipHelp);
  move->add_option("--calibration", move_opts->mapping.calibration, "Calibration file for --deg (default: the thesis arm's)");
  move->add_option("--gripper-servo-deg", move_opts->mapping.gripper_servo_deg, "Gripper servo angle with --deg")->capture_default_str();
  move->add_option("--timeout-s", move_opts->timeout_s, "Give up after this long (default: from distance and max speed)");
  move->add_flag("--json", move_opts->json, "Print the result as one JSON object");
  move->callback([move_opts] { run_move(*move_opts); });

  auto stats_opts = std::make_shared<StatsOptions>();
  auto* stats = app.add_subcommand("link-stats", "Measure the link: RTT, frames, errors, device counters");
  add_link_options(stats, stats_opts->link);
  stats->add_option("--seconds", stats_opts->seconds, "How long to probe")->capture_default_str();
  stats->add_option("--probe-hz", stats_opts->probe_hz, "Acknowledged heartbeats per second")->capture_default_str();
  stats->add_flag("--json", stats_opts->json, "Print the statistics as one JSON object");
  stats->callback([stats_opts] { run_link_stats(*stats_opts); });
}

}  // namespace telearm::cli
