// `telearm calibrate`: the calibration procedure at a terminal (docs/teleoperation.md
// "Calibration"). The operator jogs one joint at a time until the arm sits at a reference pose
// they can check (the vertical pose, a square against the base, a jig), types the reference
// angle, and the station records it with the servo angle the device is driving. One reference
// per joint fixes its offset; two or more, 10 deg or more apart, fix sign and scale too and show
// a reversed joint. `save` writes the file the station then starts with.
//
// Commands (one a line on stdin; '#' starts a comment):
//   joint J        select joint J (0-based)        + [D] / - [D]   jog it by D deg (default --step-deg)
//   goto DEG       move it to DEG (joint space)    ref DEG         record: the arm is at DEG now
//   clear          forget the joint's references   show            print the pending calibration
//   save           write it (--out)                quit            disarm and leave
// The same steps are messages for the UI and scripts (docs/api.md: calibration_record, ...).
//
// LeRobot files (docs/bus-servos.md "LeRobot calibrations"), no arm needed:
//   --import-lerobot FILE.json [-o OUT]   write telearm's calibration for --model (default: the saved one)
//   --export-lerobot OUT.json             write the calibration (--calibration, else the saved one) as LeRobot's
#include "commands.hpp"

#include "telearm/model/model_file.hpp"
#include "telearm/station/lerobot_calibration.hpp"
#include "telearm/station/script_runner.hpp"
#include "telearm/station/station.hpp"
#include "telearm/units.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>

namespace telearm::cli {

namespace {

using nlohmann::json;
using station::Station;
using station::StationSnapshot;

class CalibrationConsole {
 public:
  CalibrationConsole(Station& st, int joint, double step_deg, double rate_hz) : st_(st), joint_(joint), step_deg_(step_deg), rate_hz_(rate_hz) {}

  /// Runs to "quit" or the end of input. Returns the number of refused lines.
  int run(std::istream& in) {
    std::string line;
    while (std::getline(in, line)) {
      if (const auto hash = line.find('#'); hash != std::string::npos) line.resize(hash);
      std::istringstream words(line);
      std::string verb;
      if (!(words >> verb)) continue;
      if (verb == "quit" || verb == "exit") break;
      try {
        command(verb, words);
      } catch (const std::exception& e) {
        ++errors_;
        std::printf("! %s\n", e.what());
      }
      std::fflush(stdout);
    }
    return errors_;
  }

  [[nodiscard]] bool unsaved() const noexcept { return unsaved_; }

 private:
  static double number(std::istringstream& words, const std::string& verb, std::optional<double> fallback = std::nullopt) {
    std::string w;
    if (!(words >> w)) {
      if (fallback) return *fallback;
      throw std::invalid_argument(fmt::format("{}: expected a number of degrees after it", verb));
    }
    std::size_t used = 0;
    double v = 0;
    try {
      v = std::stod(w, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != w.size() || !std::isfinite(v)) throw std::invalid_argument(fmt::format("{}: expected a number of degrees, got '{}'", verb, w));
    return v;
  }

  json send(const json& m) {
    const json r = st_.handle(m);
    if (!r.value("ok", false)) throw std::invalid_argument(r.value("error", std::string("refused")));
    return r;
  }

  void move_to(double deg) {
    const StationSnapshot s = st_.snapshot();
    json target = json::array();
    for (int i = 0; i < s.dof; ++i) target.push_back(i == joint_ ? deg : s.q_commanded_rad[static_cast<std::size_t>(i)] / kDeg);
    send({{"type", "joint_target"}, {"deg", target}});
    // Wait for the joint to arrive (within a pulse step: 1 us is ~0.1 deg on a 180 deg servo), or
    // for 0.3 s of rest short of it (a limit or a keep-out stopped it).
    const std::uint64_t after = st_.snapshot().seq + 1;
    const std::size_t j = static_cast<std::size_t>(joint_);
    int quiet = 0;
    st_.wait_for(
        [&](const StationSnapshot& x) {
          if (x.seq <= after || !station::is_settled(x)) {
            quiet = 0;
            return false;
          }
          ++quiet;
          return (quiet >= 3 && std::abs(x.q_measured_rad[j] / kDeg - deg) < 0.15) || quiet >= 0.3 * rate_hz_;
        },
        std::chrono::seconds(15));
    where();
  }

  void where() {
    const StationSnapshot s = st_.snapshot();
    const int ch = st_.calibration().joints[static_cast<std::size_t>(joint_)].servo_channel;
    const double servo = ch >= 0 ? st_.calibration().servo_deg_from_pulse(s.backend.current_us[static_cast<std::size_t>(ch)]) : 0;
    std::printf("joint %d at %.2f deg (servo %.2f deg, %s)\n", joint_, s.q_measured_rad[static_cast<std::size_t>(joint_)] / kDeg, servo,
                station::to_string(s.state));
  }

  void command(const std::string& verb, std::istringstream& words) {
    const int dof = st_.model().dof();
    if (verb == "joint") {
      const double j = number(words, verb);
      if (j != std::floor(j) || j < 0 || j >= dof) throw std::invalid_argument(fmt::format("joint: expected 0..{}, got {}", dof - 1, j));
      joint_ = static_cast<int>(j);
      where();
    } else if (verb == "+" || verb == "-" || ((verb[0] == '+' || verb[0] == '-') && verb.size() > 1)) {
      // "+", "+ 5" and "+5" all jog.
      std::istringstream rest(verb.size() > 1 ? verb.substr(1) : std::string());
      const double d = verb.size() > 1 ? number(rest, verb.substr(0, 1)) : number(words, verb, step_deg_);
      move_to(st_.snapshot().q_commanded_rad[static_cast<std::size_t>(joint_)] / kDeg + (verb[0] == '-' ? -d : d));
    } else if (verb == "goto") {
      move_to(number(words, verb));
    } else if (verb == "ref") {
      const double ref_deg = number(words, verb);
      const json r = send({{"type", "calibration_record"}, {"joint", joint_}, {"ref_deg", ref_deg}});
      const json& f = r["fit"];
      unsaved_ = true;
      std::printf("recorded joint %d: servo %.2f deg is %.2f deg; %d reference(s): sign %+.0f, scale %.4f, offset %.2f deg%s\n", joint_,
                  r["servo_deg"].get<double>(), ref_deg,
                  f["references"].get<int>(), f["sign"].get<double>(), f["scale"].get<double>(), f["offset_servo_deg"].get<double>(),
                  f["slope_fitted"].get<bool>() ? "" : " (sign and scale kept: record a second reference 10 deg or more away to check them)");
      if (f["reversed"].get<bool>()) std::printf("joint %d is REVERSED: the servo turns it the other way than the calibration said\n", joint_);
    } else if (verb == "clear") {
      send({{"type", "calibration_clear"}, {"joint", joint_}});
      unsaved_ = true;
      std::printf("joint %d: references cleared\n", joint_);
    } else if (verb == "show") {
      std::printf("%s\n", send({{"type", "calibration_get"}})["procedure"].dump(2).c_str());
    } else if (verb == "save") {
      const json r = send({{"type", "calibration_save"}});
      unsaved_ = false;
      std::printf("saved %s (start the station with --calibration %s)\n", r["path"].get<std::string>().c_str(), r["path"].get<std::string>().c_str());
    } else if (verb == "help") {
      std::printf("joint J | + [D] | - [D] | goto DEG | ref DEG | clear | show | save | quit\n");
    } else {
      throw std::invalid_argument(fmt::format("expected joint, +, -, goto, ref, clear, show, save, help or quit; got '{}'", verb));
    }
  }

  Station& st_;
  int joint_;
  double step_deg_, rate_hz_;
  int errors_ = 0;
  bool unsaved_ = false;
};

nlohmann::json read_json_file(const std::string& path, const char* what) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(fmt::format("{}: cannot open '{}'", what, path));
  try {
    return nlohmann::json::parse(in);
  } catch (const nlohmann::json::parse_error& e) {
    throw std::invalid_argument(fmt::format("{}: '{}' is not valid JSON: {}", what, path, e.what()));
  }
}

void import_lerobot(const StationCliOptions& o, const std::string& file, std::string out) {
  const RobotModel model = load_model(o.model, {o.base_link, o.tip_link});
  const LerobotImport r = import_lerobot_calibration(read_json_file(file, "--import-lerobot"), model, file);
  for (const std::string& note : r.notes) std::fprintf(stderr, "telearm calibrate: %s\n", note.c_str());
  if (out.empty()) out = default_calibration_path(model.name());
  save_calibration(r.calibration, out);
  for (int i = 0; i < model.dof(); ++i) {
    const JointCalibration& j = r.calibration.joints[static_cast<std::size_t>(i)];
    double lo = 0, hi = 0;
    r.calibration.joint_range_rad(i, lo, hi);
    std::printf("%-14s <- motor %-14s id %3d  drive_mode %d  ticks %4d..%4d (mid %.1f)  joint %.1f..%.1f deg\n", model.actuated_joint(i).name.c_str(),
                j.bus->motor.c_str(), j.bus->id, j.bus->drive_mode, j.bus->range_min_tick, j.bus->range_max_tick, j.bus->center_tick, lo / kDeg, hi / kDeg);
  }
  if (const auto& g = r.calibration.gripper_bus)
    std::printf("%-14s <- motor %-14s id %3d  drive_mode %d  ticks %4d..%4d (0..100 %%)\n", "gripper", g->motor.c_str(), g->id, g->drive_mode,
                g->range_min_tick, g->range_max_tick);
  std::printf("wrote %s (start the station with --calibration %s)\n", out.c_str(), out.c_str());
}

void export_lerobot(const StationCliOptions& o, const std::string& out) {
  const RobotModel model = load_model(o.model, {o.base_link, o.tip_link});
  std::string from = o.calibration;
  if (from.empty() && std::filesystem::exists(default_calibration_path(model.name()))) from = default_calibration_path(model.name());
  const Calibration cal = load_calibration(from, model);
  const LerobotExport r = export_lerobot_calibration(cal, model);
  for (const std::string& note : r.notes) std::fprintf(stderr, "telearm calibrate: %s\n", note.c_str());
  const std::filesystem::path target(out);
  if (target.has_parent_path()) std::filesystem::create_directories(target.parent_path());
  std::ofstream f(out, std::ios::trunc);
  f << r.doc.dump(4) << "\n";
  f.flush();
  if (!f) throw std::runtime_error(fmt::format("--export-lerobot: cannot write '{}'", out));
  std::printf("wrote %s: %zu motors from %s\n", out.c_str(), r.doc.size(), from.empty() || from == "builtin" ? "the built-in calibration" : from.c_str());
}

}  // namespace

void add_calibrate_command(CLI::App& app) {
  struct CalibrateCli {
    StationCliOptions station;
    int joint = 0;
    double step_deg = 1;
    std::string import_lerobot, export_lerobot, out;
  };
  auto c = std::make_shared<CalibrateCli>();
  c->station.use_saved_calibration = true;
  c->station.db.clear();
  CLI::App* cal = app.add_subcommand("calibrate", "Calibrate joint by joint: jog to reference poses, record them, save the calibration file (commands on stdin; 'help')");
  add_station_options(cal, c->station);
  cal->add_option("--joint", c->joint, "Joint to start with (0-based)")->capture_default_str();
  cal->add_option("--step-deg", c->step_deg, "Jog step of '+' and '-' (deg)")->capture_default_str();
  auto* imp = cal->add_option("--import-lerobot", c->import_lerobot,
                               "Convert a LeRobot calibration file for --model into telearm's (written to -o, default the saved calibration) and leave");
  auto* exp = cal->add_option("--export-lerobot", c->export_lerobot,
                              "Write the calibration (--calibration, else the saved one, else built in) as a LeRobot calibration file and leave");
  imp->excludes(exp);
  cal->add_option("-o,--out", c->out, "--import-lerobot: where telearm's calibration goes (default: the saved one for the model)")->needs(imp);
  cal->callback([c] {
    if (!c->import_lerobot.empty()) return import_lerobot(c->station, c->import_lerobot, c->out);
    if (!c->export_lerobot.empty()) return export_lerobot(c->station, c->export_lerobot);
    if (!(c->step_deg > 0 && c->step_deg <= 30)) throw std::invalid_argument(fmt::format("--step-deg: expected 0 < step <= 30, got {}", c->step_deg));
    auto st = make_station(c->station);
    if (c->joint < 0 || c->joint >= st->model().dof())
      throw std::invalid_argument(fmt::format("--joint: expected 0..{}, got {}", st->model().dof() - 1, c->joint));
    st->start();
    const nlohmann::json info = st->handle({{"type", "calibration_get"}});
    std::printf("telearm calibrate: %s on %s; saves to %s\n", st->model().name().c_str(), st->backend().describe().c_str(),
                info["save_path"].is_string() ? info["save_path"].get<std::string>().c_str() : "(nowhere: give --calibration-out)");
    const nlohmann::json armed = st->handle({{"type", "arm"}});
    if (!armed.value("ok", false)) {
      st->stop();
      throw std::runtime_error(fmt::format("cannot arm: {}", armed.value("error", std::string("refused"))));
    }
    std::printf("armed (holding the pose it was in); 'help' lists the commands\n");
    std::fflush(stdout);
    CalibrationConsole console(*st, c->joint, c->step_deg, c->station.rate_hz);
    const int errors = console.run(std::cin);
    st->handle({{"type", "disarm"}});
    st->stop();
    if (console.unsaved()) {
      std::fprintf(stderr, "telearm calibrate: the recorded references were NOT saved ('save' writes them)\n");
      throw CLI::RuntimeError(1);
    }
    if (errors > 0) {
      std::fprintf(stderr, "telearm calibrate: %d line(s) refused\n", errors);
      throw CLI::RuntimeError(1);
    }
  });
}

}  // namespace telearm::cli
