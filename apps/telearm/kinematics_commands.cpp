// `telearm fk`, `telearm ik` and `telearm export-urdf`: one-shot and --batch (JSON lines in, one
// result a line out). Models are built-in names, model files (.json) or URDF files (.urdf, with
// --base/--tip choosing the chain). A bad batch line yields {"line":N,"error":"..."} and the run
// goes on; a bad argument exits 2.
#include "commands.hpp"
#include "json_line_scanner.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/ik_analytic.hpp"
#include "telearm/kinematics/ik_solver.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/model_file.hpp"
#include "telearm/model/urdf_export.hpp"
#include "telearm/model/urdf_import.hpp"
#include "telearm/units.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <charconv>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace telearm::cli {
namespace {

using nlohmann::json;

struct KinematicsOptions {
  std::string model = "thesis-6dof";
  std::vector<double> deg;
  std::vector<double> pose;
  std::vector<double> seed_deg;
  std::string base_link, tip_link;  // URDF chain selection
  std::string mode;                 // IK mode name; empty = the model's default
  std::string out_path;             // export-urdf
  double budget_us = 5000;          // numeric IK time budget; 0 = none (max_attempts only)
  int max_attempts = 2000;          // numeric IK attempt cap
  bool json = false;
  bool all = false;
  bool batch = false;
};

void check_values(const std::vector<double>& v, size_t expected, const std::string& what, const std::string& hint) {
  if (v.size() != expected)
    throw std::invalid_argument(fmt::format("{}: expected {} numbers, got {} ({})", what, expected, v.size(), hint));
  for (size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i])) throw std::invalid_argument(fmt::format("{}: value {} must be a finite number, got {}", what, i + 1, v[i]));
}

// Shortest decimal that reads back to the same double (std::to_chars), so batch output is
// exact and cheap.
void append_number(std::string& out, double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, r.ptr);
}

void append_array(std::string& out, const double* v, size_t n) {
  out += '[';
  for (size_t i = 0; i < n; ++i) {
    if (i) out += ',';
    append_number(out, v[i]);
  }
  out += ']';
}

struct FkOutput {
  double position_mm[3];
  double zyx_deg[3];
  double T[16];
};

FkOutput fk_output(const RobotModel& model, const std::vector<double>& q_rad) {
  const Eigen::Isometry3d T = tool_pose(model, q_rad);
  const ZyxAngles a = zyx_from_rotation(T.linear());
  FkOutput o{};
  for (int i = 0; i < 3; ++i) o.position_mm[i] = T.translation()[i];
  o.zyx_deg[0] = a.yaw_rad / kDeg;
  o.zyx_deg[1] = a.pitch_rad / kDeg;
  o.zyx_deg[2] = a.roll_rad / kDeg;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) o.T[r * 4 + c] = T.matrix()(r, c);
  return o;
}

void append_fk_json(std::string& out, const FkOutput& o) {
  out += "{\"position_mm\":";
  append_array(out, o.position_mm, 3);
  out += ",\"zyx_deg\":";
  append_array(out, o.zyx_deg, 3);
  out += ",\"T\":[";
  for (int r = 0; r < 4; ++r) {
    if (r) out += ',';
    append_array(out, o.T + r * 4, 4);
  }
  out += "]}";
}

Eigen::Isometry3d pose_from(const std::vector<double>& p) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() << p[0], p[1], p[2];
  T.linear() = rotation_from_zyx({p[3] * kDeg, p[4] * kDeg, p[5] * kDeg});
  return T;
}

RobotModel load_cli_model(const KinematicsOptions& o) {
  return load_model(o.model, {o.base_link, o.tip_link});
}

void append_ik_json(std::string& out, const IkResult& r, bool all, const IkSolver& solver) {
  out += "{\"solver\":\"";
  out += to_string(solver.method());
  out += "\",\"mode\":\"";
  out += to_string(solver.mode());
  out += "\",\"reachability\":\"";
  out += to_string(r.reachability);
  out += "\",\"solutions\":[";
  bool first = true;
  double deg[kMaxDof];
  auto add = [&](int slot) {
    const JointArray& q = r.q[static_cast<size_t>(slot)];
    for (int i = 0; i < r.dof; ++i) deg[i] = q[static_cast<size_t>(i)] / kDeg;
    if (!first) out += ',';
    first = false;
    out += "{\"deg\":";
    append_array(out, deg, static_cast<size_t>(r.dof));
    out += ",\"branch\":";
    out += static_cast<char>('0' + slot);
    out += '}';
  };
  if (all) {
    for (int s = 0; s < r.branch_count; ++s)
      if (r.status[static_cast<size_t>(s)] == BranchStatus::valid) add(s);
  } else if (r.nearest >= 0) {
    add(r.nearest);
  }
  out += ']';
  if (all) {
    out += ",\"branches\":[";
    for (int s = 0; s < r.branch_count; ++s) {
      if (s) out += ',';
      fmt::format_to(std::back_inserter(out), "\"{}\"", to_string(r.status[static_cast<size_t>(s)]));
    }
    out += ']';
  }
  const Eigen::Vector3d& p = r.T_base_tool_solved.translation();
  const ZyxAngles a = zyx_from_rotation(r.T_base_tool_solved.linear());
  const double pose[6] = {p.x(), p.y(), p.z(), a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg};
  out += ",\"solved_pose\":";
  append_array(out, pose, 6);
  out += ",\"position_residual_mm\":";
  append_number(out, r.position_residual_mm);
  out += ",\"orientation_residual_deg\":";
  append_number(out, r.orientation_residual_rad / kDeg);
  out += '}';
}

// One batch line's fields, from the fast scanner or from nlohmann::json, checked the same way.
struct BatchLine {
  struct Numbers {
    bool present = false;
    double v[16];
    size_t n = 0;
  };
  Numbers deg, pose, seed_deg;
  bool has_all = false, all = false;
};

constexpr const char* kBatchKeys = "\"deg\" (fk); \"pose\", \"seed_deg\", \"all\" (ik)";

BatchLine::Numbers* numbers_slot(BatchLine& line, std::string_view key) {
  if (key == "deg") return &line.deg;
  if (key == "pose") return &line.pose;
  if (key == "seed_deg") return &line.seed_deg;
  return nullptr;
}

[[noreturn]] void unknown_key(std::string_view key) {
  throw std::invalid_argument(fmt::format("unknown key \"{}\" (expected {})", key, kBatchKeys));
}

void check_finite_numbers(std::string_view key, const BatchLine::Numbers& nums) {
  for (size_t i = 0; i < nums.n; ++i)
    if (!std::isfinite(nums.v[i])) throw std::invalid_argument(fmt::format("\"{}\" must hold finite numbers", key));
}

BatchLine batch_line_from(const ScannedLine& scanned) {
  BatchLine line;
  for (size_t f = 0; f < scanned.count; ++f) {
    const ScannedField& field = scanned.fields[f];
    if (field.key == "all") {
      if (!field.is_bool) throw std::invalid_argument("\"all\" must be true or false");
      line.has_all = true;
      line.all = field.bool_value;
      continue;
    }
    BatchLine::Numbers* slot = numbers_slot(line, field.key);
    if (!slot) unknown_key(field.key);
    if (field.is_bool) throw std::invalid_argument(fmt::format("\"{}\" must be an array of numbers, got {}", field.key, field.bool_value));
    slot->present = true;
    slot->n = field.count;
    std::copy(field.numbers, field.numbers + field.count, slot->v);
    check_finite_numbers(field.key, *slot);
  }
  return line;
}

BatchLine batch_line_from(const json& j) {
  if (!j.is_object()) throw std::invalid_argument(fmt::format("expected a JSON object with {}, got {}", kBatchKeys, j.dump()));
  BatchLine line;
  for (const auto& [key, v] : j.items()) {
    if (key == "all") {
      if (!v.is_boolean()) throw std::invalid_argument(fmt::format("\"all\" must be true or false, got {}", v.dump()));
      line.has_all = true;
      line.all = v.get<bool>();
      continue;
    }
    BatchLine::Numbers* slot = numbers_slot(line, key);
    if (!slot) unknown_key(key);
    if (!v.is_array() || v.size() > 16) throw std::invalid_argument(fmt::format("\"{}\" must be an array of numbers, got {}", key, v.dump()));
    slot->present = true;
    for (const json& e : v) {
      if (!e.is_number()) throw std::invalid_argument(fmt::format("\"{}\" must hold numbers only, got {}", key, e.dump()));
      slot->v[slot->n++] = e.get<double>();
    }
    check_finite_numbers(key, *slot);
  }
  return line;
}

const double* required(const BatchLine::Numbers& nums, const char* key, size_t expected) {
  if (!nums.present) throw std::invalid_argument(fmt::format("missing \"{}\" (expected an array of {} numbers)", key, expected));
  if (nums.n != expected)
    throw std::invalid_argument(fmt::format("\"{}\" must be an array of {} numbers, got {}", key, expected, nums.n));
  return nums.v;
}

std::string error_line(size_t line, const std::string& what) {
  return json{{"line", line}, {"error", what}}.dump();
}

std::unique_ptr<IkSolver> make_ik(const RobotModel& model, const KinematicsOptions& o) {
  IkSolverOptions opts;
  if (!o.mode.empty()) {
    opts.mode = ik_mode_from_string(o.mode);
    if (!opts.mode)
      throw std::invalid_argument(fmt::format("--mode: expected full, position or approach, got '{}'", o.mode));
  }
  if (o.all) opts.numeric.max_solutions = kMaxIkBranches;
  opts.numeric.time_budget_us = o.budget_us;
  opts.numeric.max_attempts = o.max_attempts;
  return std::make_unique<IkSolver>(model, opts);
}

template <typename LineFn>
void run_batch(LineFn&& per_line) {
  std::ios::sync_with_stdio(false);
  std::string line, out;
  size_t n = 0;
  out.reserve(1 << 16);
  ScannedLine scanned;
  while (std::getline(std::cin, line)) {
    ++n;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    try {
      per_line(scan_json_line(line, scanned) ? batch_line_from(scanned) : batch_line_from(json::parse(line)), out);
    } catch (const json::parse_error& e) {
      out += error_line(n, fmt::format("not valid JSON: {}", e.what()));
    } catch (const std::exception& e) {
      out += error_line(n, e.what());
    }
    out += '\n';
    if (out.size() > (1 << 16) - 1024) {
      std::fwrite(out.data(), 1, out.size(), stdout);
      out.clear();
    }
  }
  std::fwrite(out.data(), 1, out.size(), stdout);
  std::fflush(stdout);
}

void run_fk(const KinematicsOptions& o) {
  const RobotModel model = load_cli_model(o);
  const size_t dof = static_cast<size_t>(model.dof());
  const std::string hint = fmt::format("model '{}' has {} joints; give joint angles in degrees", model.name(), dof);
  if (o.batch) {
    std::vector<double> q(dof);
    run_batch([&](const BatchLine& line, std::string& out) {
      if (line.pose.present || line.seed_deg.present || line.has_all)
        throw std::invalid_argument("fk lines take only \"deg\" (\"pose\", \"seed_deg\" and \"all\" are for ik)");
      const double* deg = required(line.deg, "deg", dof);
      for (size_t i = 0; i < dof; ++i) q[i] = deg[i] * kDeg;
      append_fk_json(out, fk_output(model, q));
    });
    return;
  }
  check_values(o.deg, dof, "--deg", hint);
  std::vector<double> q = o.deg;
  for (double& v : q) v *= kDeg;
  const FkOutput f = fk_output(model, q);
  if (o.json) {
    std::string out;
    append_fk_json(out, f);
    std::puts(out.c_str());
    return;
  }
  fmt::print("position_mm  {:.6f} {:.6f} {:.6f}\n", f.position_mm[0], f.position_mm[1], f.position_mm[2]);
  fmt::print("zyx_deg      {:.6f} {:.6f} {:.6f}   (yaw pitch roll, R = Rz Ry Rx)\n", f.zyx_deg[0], f.zyx_deg[1], f.zyx_deg[2]);
  fmt::print("T_base_tool\n");
  for (int r = 0; r < 4; ++r)
    fmt::print("  {:12.6f} {:12.6f} {:12.6f} {:12.6f}\n", f.T[r * 4], f.T[r * 4 + 1], f.T[r * 4 + 2], f.T[r * 4 + 3]);
}

void run_ik(const KinematicsOptions& o) {
  const RobotModel model = load_cli_model(o);
  const auto ik = make_ik(model, o);
  const size_t dof = static_cast<size_t>(model.dof());
  const std::vector<double> home = [&] {
    const Eigen::VectorXd h = model.home();
    return std::vector<double>(h.data(), h.data() + h.size());
  }();
  IkResult result;
  if (o.batch) {
    std::vector<double> seed(dof), p(6);
    run_batch([&](const BatchLine& line, std::string& out) {
      if (line.deg.present) throw std::invalid_argument("ik lines take \"pose\" (and \"seed_deg\", \"all\"); \"deg\" is for fk");
      const double* pose = required(line.pose, "pose", 6);
      p.assign(pose, pose + 6);
      if (line.seed_deg.present) {
        const double* sd = required(line.seed_deg, "seed_deg", dof);
        for (size_t i = 0; i < dof; ++i) seed[i] = sd[i] * kDeg;
      } else {
        seed = home;
      }
      ik->solve(pose_from(p), seed, result);
      append_ik_json(out, result, line.has_all ? line.all : o.all, *ik);
    });
    return;
  }
  check_values(o.pose, 6, "--pose", "x_mm y_mm z_mm yaw_deg pitch_deg roll_deg");
  std::vector<double> seed = home;
  if (!o.seed_deg.empty()) {
    check_values(o.seed_deg, dof, "--seed-deg", fmt::format("model '{}' has {} joints", model.name(), dof));
    seed = o.seed_deg;
    for (double& v : seed) v *= kDeg;
  }
  ik->solve(pose_from(o.pose), seed, result);
  if (o.json) {
    std::string out;
    append_ik_json(out, result, o.all, *ik);
    std::puts(out.c_str());
  } else {
    fmt::print("solver       {}\n", ik->description());
    fmt::print("reachability {}  (position residual {:.6f} mm, orientation residual {:.6f} deg)\n",
               to_string(result.reachability), result.position_residual_mm, result.orientation_residual_rad / kDeg);
    for (int s = 0; s < result.branch_count; ++s) {
      if (!o.all && s != result.nearest) continue;
      const JointArray& q = result.q[static_cast<size_t>(s)];
      std::string degs;
      for (int i = 0; i < result.dof; ++i) degs += fmt::format(" {:10.4f}", q[static_cast<size_t>(i)] / kDeg);
      fmt::print("branch {}  {:<15}{}\n", s, to_string(result.status[static_cast<size_t>(s)]), degs);
    }
  }
  if (result.reachability == Reachability::unreachable) throw std::runtime_error("no solution within the joint limits");
}

void run_export_urdf(const KinematicsOptions& o) {
  const RobotModel model = load_cli_model(o);
  if (o.out_path.empty() || o.out_path == "-") {
    std::fputs(urdf_from_model(model).c_str(), stdout);
    return;
  }
  save_urdf(model, o.out_path);
}

}  // namespace

void add_kinematics_commands(CLI::App& app) {
  auto opts = std::make_shared<KinematicsOptions>();

  CLI::App* fk = app.add_subcommand("fk", "Forward kinematics: joint angles (deg) -> tool pose");
  fk->add_option("--model", opts->model, kModelHelp)->capture_default_str();
  fk->add_option("--base", opts->base_link, kBaseHelp);
  fk->add_option("--tip", opts->tip_link, kTipHelp);
  fk->add_option("--deg", opts->deg, "Joint angles in degrees, one per joint");
  fk->add_flag("--json", opts->json, "Print JSON");
  fk->add_flag("--batch", opts->batch, "Read {\"deg\":[...]} lines on stdin, write one JSON result a line");
  fk->callback([opts] { run_fk(*opts); });

  CLI::App* ik = app.add_subcommand("ik", "Inverse kinematics: tool pose -> joint angles (deg)");
  ik->add_option("--model", opts->model, kModelHelp)->capture_default_str();
  ik->add_option("--base", opts->base_link, kBaseHelp);
  ik->add_option("--tip", opts->tip_link, kTipHelp);
  ik->add_option("--mode", opts->mode, "full | position | approach (default: full for 6+ joints, approach for 5)");
  ik->add_option("--budget-us", opts->budget_us, "Numeric IK: time budget per solve in us (0: none, only --max-attempts)")
      ->capture_default_str();
  ik->add_option("--max-attempts", opts->max_attempts, "Numeric IK: the seed plus random restarts, at most")->capture_default_str();
  ik->add_option("--pose", opts->pose, "x_mm y_mm z_mm yaw_deg pitch_deg roll_deg (R = Rz(yaw) Ry(pitch) Rx(roll))");
  ik->add_option("--seed-deg", opts->seed_deg, "Joint angles to stay near (default: the model's home)");
  ik->add_flag("--all", opts->all, "List every valid branch, not just the one nearest the seed");
  ik->add_flag("--json", opts->json, "Print JSON");
  ik->add_flag("--batch", opts->batch, "Read {\"pose\":[...],\"seed_deg\":[...]} lines on stdin");
  ik->callback([opts] { run_ik(*opts); });

  CLI::App* ex = app.add_subcommand("export-urdf", "Write a model as URDF (simple geometry) to --out or stdout");
  ex->add_option("--model", opts->model, kModelHelp)->capture_default_str();
  ex->add_option("--base", opts->base_link, "URDF models: the chain's base link");
  ex->add_option("--tip", opts->tip_link, "URDF models: the chain's tip link");
  ex->add_option("--out", opts->out_path, "Output file (default: stdout)");
  ex->callback([opts] { run_export_urdf(*opts); });
}

}  // namespace telearm::cli
