// LeRobot calibration files in and out (see lerobot_calibration.hpp).
#include "telearm/station/calibration_json.hpp"
#include "telearm/station/lerobot_calibration.hpp"
#include "telearm/units.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <set>
#include <stdexcept>

#include <fmt/format.h>
#include <fmt/ranges.h>

namespace telearm {
namespace {

using nlohmann::json;
const char* const kFields[] = {"id", "drive_mode", "homing_offset", "range_min", "range_max"};


std::string quoted(const std::vector<std::string>& names) {
  std::vector<std::string> q;
  for (const auto& n : names) q.push_back("'" + n + "'");
  return fmt::format("{}", fmt::join(q, ", "));
}

}  // namespace

bool is_lerobot_calibration(const json& doc) noexcept {
  if (!doc.is_object() || doc.empty() || doc.contains("telearm_calibration")) return false;
  for (const auto& item : doc.items()) {
    const json& m = item.value();
    if (!m.is_object()) return false;
    if (std::none_of(std::begin(kFields), std::end(kFields), [&](const char* f) { return m.contains(f); })) return false;
  }
  return true;
}

std::vector<LerobotMotor> parse_lerobot_calibration(const json& doc, const std::string& source) {
  if (!doc.is_object() || doc.empty())
    fail(source, fmt::format("expected a LeRobot calibration: a JSON object of motors, e.g. {{\"shoulder_pan\": {{\"id\": 1, \"drive_mode\": 0, "
                             "\"homing_offset\": 0, \"range_min\": 800, \"range_max\": 3300}}}}; got {}",
                             doc.is_object() ? "an empty object" : doc.type_name()));
  std::vector<LerobotMotor> out;
  std::map<int, std::string> by_id;
  for (const auto& [name, m] : doc.items()) {
    const std::string w = fmt::format("{}: motor '{}'", source, name);
    if (!m.is_object()) fail(w, fmt::format("expected an object with id, drive_mode, homing_offset, range_min, range_max; got {}", m.dump()));
    for (const auto& item : m.items())
      if (const std::string& k = item.key(); std::none_of(std::begin(kFields), std::end(kFields), [&](const char* f) { return k == f; }))
        fail(w, fmt::format("unknown field '{}' (expected id, drive_mode, homing_offset, range_min, range_max)", k));
    LerobotMotor mo;
    mo.name = name;
    mo.id = calibration_json::integer(m, "id", w, 0, 253);
    if (m.contains("drive_mode") && m["drive_mode"].is_number_integer() && m["drive_mode"].get<long>() != 0 && m["drive_mode"].get<long>() != 1)
      fail(w, fmt::format("field 'drive_mode' must be 0 (normal) or 1 (reversed), got {}", m["drive_mode"].dump()));
    mo.drive_mode = calibration_json::integer(m, "drive_mode", w, 0, 1);
    // Feetech's Homing_Offset is +-2047 (sign-magnitude), Dynamixel's +-1044479: take either.
    mo.homing_offset = calibration_json::integer(m, "homing_offset", w, -1044479, 1044479);
    mo.range_min = calibration_json::integer(m, "range_min", w, 0, 4095);
    mo.range_max = calibration_json::integer(m, "range_max", w, 0, 4095);
    if (mo.range_min >= mo.range_max)
      fail(w, fmt::format("range_min ({}) must be below range_max ({})", mo.range_min, mo.range_max));
    if (const auto [it, fresh] = by_id.emplace(mo.id, name); !fresh)
      fail(w, fmt::format("field 'id': {} is also the id of motor '{}' (each motor needs its own id)", mo.id, it->second));
    out.push_back(mo);
  }
  std::sort(out.begin(), out.end(), [](const LerobotMotor& a, const LerobotMotor& b) { return a.id < b.id; });
  return out;
}

LerobotImport import_lerobot_calibration(const json& doc, const RobotModel& model, const std::string& source) {
  const std::vector<LerobotMotor> motors = parse_lerobot_calibration(doc, source);
  const int dof = model.dof();
  // Targets: the arm joints in model order, then the gripper (the jaw joint's name, or "gripper").
  std::vector<std::string> targets;
  for (int i = 0; i < dof; ++i) targets.push_back(model.actuated_joint(i).name);
  const std::string gripper_name = model.gripper() ? model.gripper()->name : "gripper";
  targets.push_back(gripper_name);
  std::vector<std::optional<LerobotMotor>> assigned(targets.size());
  std::vector<LerobotMotor> rest;
  for (const LerobotMotor& m : motors) {
    auto it = std::find(targets.begin(), targets.end(), m.name);
    if (it == targets.end() && m.name == "gripper") it = targets.end() - 1;  // LeRobot's name for the jaw
    const auto k = static_cast<std::size_t>(it - targets.begin());
    if (it != targets.end() && !assigned[k]) assigned[k] = m;
    else rest.push_back(m);  // in id order
  }
  LerobotImport r;
  std::vector<std::string> by_order;
  for (std::size_t k = 0; k < targets.size() && !rest.empty(); ++k) {
    if (assigned[k]) continue;
    assigned[k] = rest.front();
    by_order.push_back(fmt::format("'{}' (id {}) -> '{}'", rest.front().name, rest.front().id, targets[k]));
    rest.erase(rest.begin());
  }
  if (!by_order.empty())
    r.notes.push_back(fmt::format("{}: motor names differ from the model's joints; matched by id order: {}", source, fmt::join(by_order, ", ")));
  std::vector<std::string> unmapped, unmotored;
  for (const LerobotMotor& m : rest) unmapped.push_back(fmt::format("{} (id {})", m.name, m.id));
  for (int i = 0; i < dof; ++i)
    if (!assigned[static_cast<std::size_t>(i)]) unmotored.push_back(targets[static_cast<std::size_t>(i)]);
  if (!unmapped.empty() || !unmotored.empty()) {
    std::vector<std::string> parts;
    if (!unmapped.empty()) parts.push_back(fmt::format("motors the model '{}' has no joint for: {}", model.name(), quoted(unmapped)));
    if (!unmotored.empty()) parts.push_back(fmt::format("joints without a motor: {}", quoted(unmotored)));
    std::vector<std::string> joint_names(targets.begin(), targets.end());
    fail(source, fmt::format("cannot map the LeRobot calibration onto model '{}' (joints {}): {}", model.name(), quoted(joint_names),
                             fmt::join(parts, "; ")));
  }
  Calibration& c = r.calibration;
  c.model = model.name();
  auto bus_of = [](const LerobotMotor& m) {
    BusServoCalibration b;
    b.id = m.id;
    b.center_tick = 0.5 * (m.range_min + m.range_max);
    b.drive_mode = m.drive_mode;
    b.range_min_tick = m.range_min;
    b.range_max_tick = m.range_max;
    b.homing_offset = m.homing_offset;
    b.motor = m.name;
    return b;
  };
  for (int i = 0; i < dof; ++i) {
    const LerobotMotor& m = *assigned[static_cast<std::size_t>(i)];
    JointCalibration j;
    j.servo_channel = i;
    j.sign = 1;
    j.scale = kLerobotScale;
    j.offset_servo_deg = 90;
    j.bus = bus_of(m);
    const double a = j.bus->servo_deg_at(m.range_min), b = j.bus->servo_deg_at(m.range_max);
    j.servo_min_deg = std::min(a, b);
    j.servo_max_deg = std::max(a, b);
    c.joints.push_back(j);
  }
  if (const auto& g = assigned.back()) {
    c.gripper_channel = dof;
    c.gripper_bus = bus_of(*g);
    if (!model.gripper()) r.notes.push_back(fmt::format("{}: motor '{}' drives the gripper control (model '{}' draws no jaw)", source, g->name, model.name()));
  } else {
    c.gripper_channel = -1;
    r.notes.push_back(fmt::format("{}: no gripper motor: the gripper ('{}') is not driven", source, gripper_name));
  }
  c.validate(model);
  return r;
}

LerobotExport export_lerobot_calibration(const Calibration& c, const RobotModel& model) {
  c.validate(model);
  LerobotExport r;
  r.doc = json::object();
  std::set<int> ids;
  auto put = [&](const std::string& name, int id, int drive_mode, int homing_offset, int range_min, int range_max) {
    if (r.doc.contains(name)) throw std::invalid_argument(fmt::format("export: two servos would be motor '{}'", name));
    r.doc[name] = {{"id", id}, {"drive_mode", drive_mode}, {"homing_offset", homing_offset}, {"range_min", range_min}, {"range_max", range_max}};
    ids.insert(id);
  };
  for (int i = 0; i < model.dof(); ++i) {
    const JointCalibration& j = c.joints[static_cast<std::size_t>(i)];
    const std::string joint = model.actuated_joint(i).name;
    if (j.servo_channel < 0) {
      r.notes.push_back(fmt::format("joint '{}' is virtual (no servo): left out", joint));
      continue;
    }
    const std::string name = j.bus && !j.bus->motor.empty() ? j.bus->motor : joint;
    if (j.bus && j.sign == 1 && std::abs(j.scale - kLerobotScale) < 1e-12 && std::abs(j.offset_servo_deg - 90) < 1e-9 &&
        std::abs(j.bus->center_tick - 0.5 * (j.bus->range_min_tick + j.bus->range_max_tick)) < 1e-9) {
      // Imported and unchanged: LeRobot's own numbers.
      put(name, j.bus->id, j.bus->drive_mode, j.bus->homing_offset, j.bus->range_min_tick, j.bus->range_max_tick);
      continue;
    }
    BusServoCalibration b;
    if (j.bus) b = *j.bus;
    else b.id = j.servo_channel + 1;  // the bus backend's default ids
    // Present ticks per joint degree, and the tick at q = 0.
    const double k = b.dir() * j.sign * j.scale * 4096.0 / 360.0;
    const double mid = b.center_tick + b.dir() * (j.offset_servo_deg - 90) * 4096.0 / 360.0;
    if (std::abs(std::abs(k) * 360.0 / 4095.0 - 1) > 1e-3)
      r.notes.push_back(fmt::format("joint '{}': {:.4f} ticks per joint degree, but LeRobot's degrees are 4095/360 = 11.375 ticks: "
                                    "LeRobot will read this joint {:.3f} times its angle", joint, std::abs(k), std::abs(k) * 360.0 / 4095.0));
    double lo = 0, hi = 0;
    c.joint_range_rad(i, lo, hi);
    // Half the range in ticks: inside the joint's limits both as the servo moves (k ticks per
    // degree) and as LeRobot reads it back (4095/360 ticks per degree).
    const double q_half_deg = std::min(std::abs(lo), std::abs(hi)) / kDeg;
    double half = q_half_deg * std::min(std::abs(k), 4095.0 / 360.0);
    if (j.bus) half = std::min({half, mid - b.range_min_tick, b.range_max_tick - mid});
    if (std::abs(k * lo / kDeg) != std::abs(k * hi / kDeg))
      r.notes.push_back(fmt::format("joint '{}': range {:.1f} .. {:.1f} deg narrowed to +-{:.1f} deg (LeRobot's range is symmetric about q = 0)",
                                    joint, lo / kDeg, hi / kDeg, q_half_deg));
    if (!(half >= 1)) throw std::invalid_argument(fmt::format("export: joint '{}' has no travel around q = 0 within its limits", joint));
    // Move mid to 2048 through the homing offset (Feetech: Present = Actual - Homing_Offset, so
    // a larger offset reads lower), wrapped into Feetech's +-2047 by whole turns.
    int d = static_cast<int>(std::lround(mid - 2048));
    int offset = b.homing_offset + d;
    while (offset > 2047) offset -= 4096, d -= 4096;
    while (offset < -2047) offset += 4096, d += 4096;
    const double m2 = std::round(2 * (mid - d)) / 2;  // LeRobot's mid is a half-integer at best
    half = std::min({half, m2, 4095 - m2});
    const int range_min = static_cast<int>(std::ceil(m2 - half));
    const int range_max = static_cast<int>(std::lround(2 * m2)) - range_min;
    put(name, b.id, k < 0 ? 1 : 0, offset, range_min, range_max);
  }
  if (c.gripper_channel >= 0) {
    const std::string name = c.gripper_bus && !c.gripper_bus->motor.empty() ? c.gripper_bus->motor : "gripper";
    if (c.gripper_bus) {
      put(name, c.gripper_bus->id, c.gripper_bus->drive_mode, c.gripper_bus->homing_offset, c.gripper_bus->range_min_tick, c.gripper_bus->range_max_tick);
    } else {
      // The Station's default jaw travel, servo 30 (closed) .. 150 (open) deg, around tick 2048.
      const int lo = static_cast<int>(std::lround(2048 + (30 - 90) * 4096.0 / 360.0)), hi = static_cast<int>(std::lround(2048 + (150 - 90) * 4096.0 / 360.0));
      put(name, c.gripper_channel + 1, 0, 0, lo, hi);
      r.notes.push_back(fmt::format("gripper: no bus map in the calibration: range {} .. {} (servo 30 .. 150 deg, the station's default)", lo, hi));
    }
  }
  if (ids.size() != r.doc.size()) throw std::invalid_argument("export: two servos share a bus id");
  return r;
}

void bus_map_into(const Calibration& cal, station::BackendOptions& bo) {
  int channels = cal.gripper_channel + 1;
  for (const auto& j : cal.joints) channels = std::max(channels, j.servo_channel + 1);
  bo.bus_channels = std::max(channels, 1);
  if (!cal.has_bus_map()) return;
  const auto n = static_cast<std::size_t>(bo.bus_channels);
  bo.bus_ids.assign(n, 0);
  for (std::size_t c = 0; c < n; ++c) bo.bus_ids[c] = static_cast<std::uint8_t>(c + 1);
  bo.bus_center_ticks.assign(n, 2048);
  bo.bus_dirs.assign(n, 1);
  bo.bus_homing_offsets.assign(n, 0);
  bo.bus_min_ticks.assign(n, NAN);
  bo.bus_max_ticks.assign(n, NAN);
  auto put = [&](int channel, const BusServoCalibration& b) {
    const auto c = static_cast<std::size_t>(channel);
    bo.bus_ids[c] = static_cast<std::uint8_t>(b.id);
    bo.bus_center_ticks[c] = b.center_tick;
    bo.bus_dirs[c] = b.dir();
    bo.bus_homing_offsets[c] = b.homing_offset;
    bo.bus_min_ticks[c] = b.range_min_tick;
    bo.bus_max_ticks[c] = b.range_max_tick;
  };
  for (const auto& j : cal.joints)
    if (j.bus && j.servo_channel >= 0) put(j.servo_channel, *j.bus);
  if (cal.gripper_bus && cal.gripper_channel >= 0) put(cal.gripper_channel, *cal.gripper_bus);
}

}  // namespace telearm
