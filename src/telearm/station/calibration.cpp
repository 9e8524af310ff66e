// Joint space <-> servo space (see calibration.hpp).
#include "telearm/station/calibration.hpp"
#include "telearm/station/calibration_json.hpp"
#include "telearm/units.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <cstdint>
#include <set>
#include <stdexcept>

#include <fmt/format.h>

namespace telearm {
namespace {

using nlohmann::json;

using calibration_json::integer;

double num(const json& j, const char* key, const std::string& where) {
  if (!j.contains(key)) fail(where, fmt::format("missing field '{}' (expected a finite number)", key));
  if (!j[key].is_number() || !std::isfinite(j[key].get<double>()))
    fail(where, fmt::format("field '{}' must be a finite number, got {}", key, j[key].dump()));
  return j[key].get<double>();
}

void only_keys(const json& j, const std::set<std::string>& keys, const std::string& where) {
  for (const auto& [k, v] : j.items())
    if (!keys.count(k)) fail(where, fmt::format("unknown key '{}'", k));
}

void check_bus(const BusServoCalibration& b, const std::string& w) {
  if (b.id < 0 || b.id > 253) fail(w, fmt::format("bus id must be 0..253, got {}", b.id));
  if (b.drive_mode != 0 && b.drive_mode != 1) fail(w, fmt::format("bus drive_mode must be 0 or 1, got {}", b.drive_mode));
  if (!std::isfinite(b.center_tick)) fail(w, "bus center_tick must be finite");
  if (b.range_min_tick < 0 || b.range_max_tick > 4095 || b.range_min_tick >= b.range_max_tick)
    fail(w, fmt::format("bus range must satisfy 0 <= range_min_tick < range_max_tick <= 4095, got {} .. {}", b.range_min_tick, b.range_max_tick));
}

}  // namespace

json BusServoCalibration::to_json() const {
  json j{{"id", id}, {"center_tick", center_tick}, {"drive_mode", drive_mode}, {"range_min_tick", range_min_tick},
         {"range_max_tick", range_max_tick}, {"homing_offset", homing_offset}};
  if (!motor.empty()) j["motor"] = motor;
  return j;
}

BusServoCalibration BusServoCalibration::from_json(const json& j, const std::string& w) {
  if (!j.is_object()) fail(w, fmt::format("expected an object with id, center_tick, drive_mode, range_min_tick, range_max_tick, homing_offset; got {}", j.dump()));
  only_keys(j, {"id", "center_tick", "drive_mode", "range_min_tick", "range_max_tick", "homing_offset", "motor"}, w);
  BusServoCalibration b;
  b.id = integer(j, "id", w, 0, 253);
  b.center_tick = num(j, "center_tick", w);
  b.drive_mode = integer(j, "drive_mode", w, 0, 1);
  b.range_min_tick = integer(j, "range_min_tick", w, 0, 4095);
  b.range_max_tick = integer(j, "range_max_tick", w, 0, 4095);
  b.homing_offset = integer(j, "homing_offset", w, -32768, 32767);
  if (j.contains("motor")) {
    if (!j["motor"].is_string()) fail(w, fmt::format("field 'motor' must be a string, got {}", j["motor"].dump()));
    b.motor = j["motor"].get<std::string>();
  }
  check_bus(b, w);
  return b;
}

bool Calibration::has_bus_map() const noexcept {
  if (gripper_bus) return true;
  return std::any_of(joints.begin(), joints.end(), [](const JointCalibration& j) { return j.bus.has_value(); });
}

std::optional<std::pair<double, double>> Calibration::gripper_servo_deg() const noexcept {
  if (!gripper_bus) return std::nullopt;
  const BusServoCalibration& b = *gripper_bus;
  const double at_min = b.servo_deg_at(b.range_min_tick), at_max = b.servo_deg_at(b.range_max_tick);
  // LeRobot's gripper: 0 % at range_min, 100 % at range_max; drive_mode 1 reads it the other way.
  return b.drive_mode == 1 ? std::make_pair(at_max, at_min) : std::make_pair(at_min, at_max);
}

Calibration Calibration::thesis_default(const RobotModel& model) {
  const bool five = model.dof() == 5;
  if (model.dof() != 5 && model.dof() != 6)
    throw std::invalid_argument(fmt::format("the thesis calibration fits thesis-6dof or thesis-5dof, got model '{}' with {} joints", model.name(), model.dof()));
  // Vertical configuration: servo (base, shoulder, elbow, pitch, roll) = (80, 80, 38, 105, 68)
  // at q = (0, 90, 0, [q4 = 0], 90, 0) deg.
  struct Row {
    int channel;
    double servo_at_vertical, q_vertical_deg;
  };
  const Row base{0, 80, 0}, shoulder{1, 80, 90}, elbow{2, 38, 0}, pitch{3, 105, 90}, roll{4, 68, 0};
  std::vector<Row> rows = {base, shoulder, elbow};
  if (!five) rows.push_back({-1, 0, 0});  // virtual forearm roll: no servo
  rows.push_back(pitch);
  rows.push_back(roll);
  Calibration c;
  c.model = model.name();
  for (const Row& r : rows) {
    JointCalibration j;
    j.servo_channel = r.channel;
    j.offset_servo_deg = r.servo_at_vertical - r.q_vertical_deg;
    c.joints.push_back(j);
  }
  c.validate(model);
  return c;
}

Calibration Calibration::default_for(const RobotModel& model) {
  if ((model.name() == "thesis-6dof" && model.dof() == 6) || (model.name() == "thesis-5dof" && model.dof() == 5))
    return thesis_default(model);
  constexpr int kChannels = 6;  // the firmware's servo outputs
  if (model.dof() > kChannels)
    throw std::invalid_argument(fmt::format(
        "model '{}' has {} joints but the firmware drives at most {} servo channels: the generic calibration cannot map it",
        model.name(), model.dof(), kChannels));
  Calibration c;
  c.model = model.name();
  const Eigen::VectorXd home = model.home();
  for (int i = 0; i < model.dof(); ++i) {
    JointCalibration j;  // sign +1, scale 1, offset 90, range 0..180 (the struct's defaults)
    j.servo_channel = i;
    c.joints.push_back(j);
    const double s = c.servo_deg(i, home[i]);
    if (!(s >= j.servo_min_deg && s <= j.servo_max_deg))
      throw std::invalid_argument(fmt::format(
          "model '{}': home of joint {} ('{}') is {:.1f} deg, outside the generic calibration's [-90, 90] deg: give a calibration file",
          model.name(), i, model.actuated_joint(i).name, home[i] / kDeg));
  }
  c.gripper_channel = model.dof() < kChannels ? model.dof() : -1;
  c.validate(model);
  return c;
}

void Calibration::validate(const RobotModel& m) const {
  const std::string where = fmt::format("calibration for '{}'", model);
  if (static_cast<int>(joints.size()) != m.dof())
    fail(where, fmt::format("expected {} joints (model '{}'), got {}", m.dof(), m.name(), joints.size()));
  if (!(std::isfinite(pulse_min_us) && std::isfinite(pulse_max_us) && pulse_min_us < pulse_max_us))
    fail(where, fmt::format("pulse range must be finite and increasing, got {} .. {} us", pulse_min_us, pulse_max_us));
  std::set<int> used, ids;
  if (gripper_channel >= 0) used.insert(gripper_channel);
  if (gripper_bus) {
    if (gripper_channel < 0) fail(where, "gripper_bus is given but gripper_channel is -1 (no gripper servo)");
    check_bus(*gripper_bus, where + " gripper_bus");
    ids.insert(gripper_bus->id);
  }
  if (gripper_channel < -1 || gripper_channel > 5) fail(where, fmt::format("gripper_channel must be -1 or 0..5, got {}", gripper_channel));
  for (size_t i = 0; i < joints.size(); ++i) {
    const JointCalibration& j = joints[i];
    const std::string w = fmt::format("{} joint {} ('{}')", where, i, m.actuated_joint(static_cast<int>(i)).name);
    if (j.servo_channel < -1 || j.servo_channel > 5) fail(w, fmt::format("servo_channel must be -1 (virtual) or 0..5, got {}", j.servo_channel));
    if (j.servo_channel >= 0 && !used.insert(j.servo_channel).second) fail(w, fmt::format("servo channel {} is used twice", j.servo_channel));
    if (j.sign != 1 && j.sign != -1) fail(w, fmt::format("sign must be +1 or -1, got {}", j.sign));
    if (!(std::isfinite(j.scale) && j.scale > 0)) fail(w, fmt::format("scale must be a finite number > 0, got {}", j.scale));
    if (!std::isfinite(j.offset_servo_deg)) fail(w, "offset_servo_deg must be finite");
    if (!(std::isfinite(j.servo_min_deg) && std::isfinite(j.servo_max_deg) && j.servo_min_deg <= j.servo_max_deg))
      fail(w, fmt::format("servo range must satisfy min <= max, got {} .. {}", j.servo_min_deg, j.servo_max_deg));
    if (j.bus) {
      if (j.servo_channel < 0) fail(w, "has bus fields but no servo channel (a virtual joint)");
      check_bus(*j.bus, w + " bus");
      if (!ids.insert(j.bus->id).second) fail(w, fmt::format("bus id {} is used twice", j.bus->id));
    }
  }
}

double Calibration::servo_deg(int i, double q_rad) const noexcept {
  const JointCalibration& j = joints[static_cast<size_t>(i)];
  return j.offset_servo_deg + j.sign * j.scale * (q_rad / kDeg);
}

double Calibration::joint_rad(int i, double s) const noexcept {
  const JointCalibration& j = joints[static_cast<size_t>(i)];
  return (s - j.offset_servo_deg) / (j.sign * j.scale) * kDeg;
}

double Calibration::pulse_us(double s) const noexcept { return pulse_min_us + (pulse_max_us - pulse_min_us) * s / 180.0; }

double Calibration::servo_deg_from_pulse(double p) const noexcept { return (p - pulse_min_us) * 180.0 / (pulse_max_us - pulse_min_us); }

void Calibration::joint_range_rad(int i, double& lo, double& hi) const noexcept {
  const JointCalibration& j = joints[static_cast<size_t>(i)];
  if (j.servo_channel < 0) {
    lo = hi = 0;
    return;
  }
  const double a = joint_rad(i, j.servo_min_deg), b = joint_rad(i, j.servo_max_deg);
  lo = std::min(a, b);
  hi = std::max(a, b);
}

bool Calibration::pulses_from_joints(std::span<const double> q, std::span<double, 6> pulses, double gripper_pulse_us) const noexcept {
  double out[6];
  for (size_t c = 0; c < 6; ++c) out[c] = pulses[c];
  if (gripper_channel >= 0) out[gripper_channel] = gripper_pulse_us;
  for (size_t i = 0; i < joints.size() && i < q.size(); ++i) {
    const JointCalibration& j = joints[i];
    if (j.servo_channel < 0) continue;
    const double s = servo_deg(static_cast<int>(i), q[i]);
    if (!(s >= j.servo_min_deg - 1e-9 && s <= j.servo_max_deg + 1e-9)) return false;
    out[j.servo_channel] = pulse_us(s);
  }
  for (size_t c = 0; c < 6; ++c) pulses[c] = out[c];
  return true;
}

void Calibration::record_offset(int i, double q_ref_rad, double servo_deg_at_ref) {
  if (i < 0 || static_cast<size_t>(i) >= joints.size())
    throw std::invalid_argument(fmt::format("record_offset: joint index must be 0..{}, got {}", joints.size() - 1, i));
  if (!std::isfinite(q_ref_rad) || !std::isfinite(servo_deg_at_ref)) throw std::invalid_argument("record_offset: values must be finite");
  JointCalibration& j = joints[static_cast<size_t>(i)];
  j.offset_servo_deg = servo_deg_at_ref - j.sign * j.scale * (q_ref_rad / kDeg);
}

json Calibration::to_json() const {
  json doc;
  doc["telearm_calibration"] = 1;
  doc["model"] = model;
  doc["pulse_min_us"] = pulse_min_us;
  doc["pulse_max_us"] = pulse_max_us;
  doc["gripper_channel"] = gripper_channel;
  if (gripper_bus) doc["gripper_bus"] = gripper_bus->to_json();
  json js = json::array();
  for (const JointCalibration& j : joints) {
    js.push_back({{"servo_channel", j.servo_channel}, {"sign", j.sign}, {"scale", j.scale}, {"offset_servo_deg", j.offset_servo_deg},
                  {"servo_min_deg", j.servo_min_deg}, {"servo_max_deg", j.servo_max_deg}});
    if (j.bus) js.back()["bus"] = j.bus->to_json();
  }
  doc["joints"] = js;
  return doc;
}

Calibration Calibration::from_json(const json& doc, const std::string& source) {
  if (!doc.is_object()) fail(source, "expected a JSON object");
  only_keys(doc, {"telearm_calibration", "model", "pulse_min_us", "pulse_max_us", "gripper_channel", "gripper_bus", "joints"}, source);
  if (num(doc, "telearm_calibration", source) != 1) fail(source, "field 'telearm_calibration' must be 1 (the format version)");
  Calibration c;
  if (!doc.contains("model") || !doc["model"].is_string()) fail(source, "field 'model' must be a string");
  c.model = doc["model"].get<std::string>();
  c.pulse_min_us = num(doc, "pulse_min_us", source);
  c.pulse_max_us = num(doc, "pulse_max_us", source);
  c.gripper_channel = static_cast<int>(num(doc, "gripper_channel", source));
  if (doc.contains("gripper_bus")) c.gripper_bus = BusServoCalibration::from_json(doc["gripper_bus"], source + ": gripper_bus");
  if (!doc.contains("joints") || !doc["joints"].is_array()) fail(source, "field 'joints' must be an array");
  size_t k = 0;
  for (const json& j : doc["joints"]) {
    const std::string w = fmt::format("{}: joints[{}]", source, k++);
    if (!j.is_object()) fail(w, "expected an object");
    only_keys(j, {"servo_channel", "sign", "scale", "offset_servo_deg", "servo_min_deg", "servo_max_deg", "bus"}, w);
    JointCalibration jc;
    jc.servo_channel = static_cast<int>(num(j, "servo_channel", w));
    jc.sign = num(j, "sign", w);
    jc.scale = num(j, "scale", w);
    jc.offset_servo_deg = num(j, "offset_servo_deg", w);
    jc.servo_min_deg = num(j, "servo_min_deg", w);
    jc.servo_max_deg = num(j, "servo_max_deg", w);
    if (j.contains("bus")) jc.bus = BusServoCalibration::from_json(j["bus"], w + ".bus");
    c.joints.push_back(jc);
  }
  return c;
}

std::optional<bool> detect_reversed_joint(std::span<const double> commanded, std::span<const double> measured, double min_step) {
  if (commanded.size() != measured.size())
    throw std::invalid_argument(fmt::format("detect_reversed_joint: {} commanded steps but {} measured", commanded.size(), measured.size()));
  int agree = 0, disagree = 0;
  for (size_t i = 0; i < commanded.size(); ++i) {
    if (std::abs(commanded[i]) < min_step || std::abs(measured[i]) < min_step) continue;
    ((commanded[i] > 0) == (measured[i] > 0) ? agree : disagree)++;
  }
  if (agree + disagree < 3) return std::nullopt;
  return disagree > agree;
}

CalibrationProcedure::CalibrationProcedure(Calibration start) : start_(std::move(start)), current_(start_) {}

namespace {
constexpr double kMinSlope = 0.2, kMaxSlope = 5, kMaxMisfitDeg = 5, kMinSpanDeg = 10;
}

JointCalibrationFit CalibrationProcedure::fit(int joint, const std::vector<CalibrationReference>& all, JointCalibration& out) const {
  const JointCalibration& s = start_.joints[static_cast<size_t>(joint)];
  std::vector<CalibrationReference> refs;
  for (const CalibrationReference& r : all)
    if (r.joint == joint) refs.push_back(r);
  JointCalibrationFit f;
  f.joint = joint;
  f.references = static_cast<int>(refs.size());
  out = s;
  if (refs.empty()) {
    f.sign = s.sign, f.scale = s.scale, f.offset_servo_deg = s.offset_servo_deg;
    return f;
  }
  double qmin = 1e300, qmax = -1e300;
  for (const auto& r : refs) qmin = std::min(qmin, r.q_ref_rad / kDeg), qmax = std::max(qmax, r.q_ref_rad / kDeg);
  const double n = static_cast<double>(refs.size());
  double k = s.sign * s.scale, b = 0;
  if (refs.size() >= 2 && qmax - qmin >= kMinSpanDeg) {
    // Least squares servo = b + k q over the references.
    double mq = 0, ms = 0;
    for (const auto& r : refs) mq += r.q_ref_rad / kDeg / n, ms += r.servo_deg / n;
    double sqq = 0, sqs = 0;
    for (const auto& r : refs) {
      const double dq = r.q_ref_rad / kDeg - mq;
      sqq += dq * dq;
      sqs += dq * (r.servo_deg - ms);
    }
    k = sqs / sqq;
    b = ms - k * mq;
    if (!(std::abs(k) >= kMinSlope && std::abs(k) <= kMaxSlope))
      throw std::invalid_argument(fmt::format(
          "joint {}: the references give {:.3f} servo deg per joint deg (expected {}..{} in magnitude): "
          "check the reference angles and that the joint moved between them", joint, k, kMinSlope, kMaxSlope));
    f.slope_fitted = true;
  } else {
    for (const auto& r : refs) b += (r.servo_deg - k * r.q_ref_rad / kDeg) / n;
  }
  for (const auto& r : refs) f.residual_deg = std::max(f.residual_deg, std::abs(r.servo_deg - (b + k * r.q_ref_rad / kDeg)));
  if (f.residual_deg > kMaxMisfitDeg)
    throw std::invalid_argument(fmt::format(
        "joint {}: the references disagree by up to {:.1f} servo deg (at most {} expected): one reference angle is "
        "probably wrong; clear the joint's references and record them again", joint, f.residual_deg, kMaxMisfitDeg));
  out.sign = k < 0 ? -1 : 1;
  out.scale = std::abs(k);
  out.offset_servo_deg = b;
  f.sign = out.sign, f.scale = out.scale, f.offset_servo_deg = out.offset_servo_deg;
  f.reversed = out.sign != s.sign;
  return f;
}

JointCalibrationFit CalibrationProcedure::record(int joint, double q_ref_rad, double servo_deg) {
  if (joint < 0 || static_cast<size_t>(joint) >= start_.joints.size())
    throw std::invalid_argument(fmt::format("calibration: joint must be 0..{}, got {}", start_.joints.size() - 1, joint));
  if (start_.joints[static_cast<size_t>(joint)].servo_channel < 0)
    throw std::invalid_argument(fmt::format("calibration: joint {} has no servo (a virtual joint held at 0)", joint));
  if (!std::isfinite(q_ref_rad) || std::abs(q_ref_rad / kDeg) > 360)
    throw std::invalid_argument(fmt::format("calibration: the reference angle must be finite and within +-360 deg, got {} deg", q_ref_rad / kDeg));
  // 0..180 for a hobby servo; a bus servo's range (e.g. from a LeRobot file) may reach past it.
  const JointCalibration& sj = start_.joints[static_cast<size_t>(joint)];
  const double smin = std::min(0.0, sj.servo_min_deg), smax = std::max(180.0, sj.servo_max_deg);
  if (!std::isfinite(servo_deg) || servo_deg < smin || servo_deg > smax)
    throw std::invalid_argument(fmt::format("calibration: the servo angle must be within {:g}..{:g} deg, got {}", smin, smax, servo_deg));
  // Recording the same reference again (within 0.5 deg) replaces it: the operator re-did it.
  std::vector<CalibrationReference> next;
  for (const CalibrationReference& r : refs_)
    if (r.joint != joint || std::abs(r.q_ref_rad - q_ref_rad) >= 0.5 * kDeg) next.push_back(r);
  next.push_back({joint, q_ref_rad, servo_deg});
  JointCalibration j;
  const JointCalibrationFit f = fit(joint, next, j);  // throws before anything changes
  refs_ = std::move(next);
  current_.joints[static_cast<size_t>(joint)] = j;
  return f;
}

void CalibrationProcedure::clear(int joint) {
  if (joint < 0 || static_cast<size_t>(joint) >= start_.joints.size())
    throw std::invalid_argument(fmt::format("calibration: joint must be 0..{}, got {}", start_.joints.size() - 1, joint));
  std::erase_if(refs_, [joint](const CalibrationReference& r) { return r.joint == joint; });
  current_.joints[static_cast<size_t>(joint)] = start_.joints[static_cast<size_t>(joint)];
}

json to_json(const JointCalibrationFit& f) {
  return {{"joint", f.joint}, {"references", f.references}, {"slope_fitted", f.slope_fitted}, {"reversed", f.reversed},
          {"sign", f.sign}, {"scale", f.scale}, {"offset_servo_deg", f.offset_servo_deg}, {"residual_deg", f.residual_deg}};
}

json CalibrationProcedure::to_json() const {
  json refs = json::array(), fits = json::array();
  for (const CalibrationReference& r : refs_) refs.push_back({{"joint", r.joint}, {"ref_deg", r.q_ref_rad / kDeg}, {"servo_deg", r.servo_deg}});
  for (int i = 0; i < static_cast<int>(start_.joints.size()); ++i) {
    JointCalibration unused;
    fits.push_back(telearm::to_json(fit(i, refs_, unused)));
  }
  return {{"calibration", current_.to_json()}, {"references", refs}, {"fits", fits}};
}

void save_calibration(const Calibration& c, const std::string& path) {
  namespace fs = std::filesystem;
  const fs::path target(path);
  std::error_code ec;
  if (target.has_parent_path()) fs::create_directories(target.parent_path(), ec);
  const fs::path tmp = target.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << c.to_json().dump(2) << "\n";
    out.flush();
    if (!out) throw std::runtime_error(fmt::format("cannot write the calibration to '{}'", tmp.string()));
  }
  if (fs::exists(target, ec)) {
    fs::copy_file(target, target.string() + ".bak", fs::copy_options::overwrite_existing, ec);
    if (ec) throw std::runtime_error(fmt::format("cannot keep the old calibration as '{}.bak': {}", path, ec.message()));
  }
  fs::rename(tmp, target, ec);
  if (ec) throw std::runtime_error(fmt::format("cannot write the calibration to '{}': {}", path, ec.message()));
}

}  // namespace telearm
