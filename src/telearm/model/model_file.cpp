// Model file load/save. Strict: unknown keys, missing fields, wrong types and non-finite
// numbers are errors, because a silently ignored typo in a limit is how an arm hits itself.
#include "telearm/errors.hpp"
#include "telearm/model/model_file.hpp"

#include "telearm/model/builtin_models.hpp"
#include "telearm/model/urdf_import.hpp"
#include "telearm/units.hpp"

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>

#include <fmt/format.h>

namespace telearm {
namespace {

using nlohmann::json;
constexpr int kFormatVersion = 1;

void reject_unknown_keys(const json& obj, const std::set<std::string>& allowed, const std::string& where) {
  for (const auto& [key, value] : obj.items()) {
    if (!allowed.count(key)) {
      std::string list;
      for (const auto& k : allowed) list += (list.empty() ? "" : ", ") + k;
      fail(where, fmt::format("unknown key '{}' (expected one of: {})", key, list));
    }
  }
}

double number(const json& obj, const std::string& key, const std::string& where) {
  if (!obj.contains(key)) fail(where, fmt::format("missing field '{}' (expected a finite number)", key));
  const json& v = obj.at(key);
  if (!v.is_number()) fail(where, fmt::format("field '{}' must be a finite number, got {}", key, v.dump()));
  const double d = v.get<double>();
  if (!std::isfinite(d)) fail(where, fmt::format("field '{}' must be a finite number, got {}", key, v.dump()));
  return d;
}

double number_or(const json& obj, const std::string& key, double fallback, const std::string& where) {
  return obj.contains(key) ? number(obj, key, where) : fallback;
}

std::string string_field(const json& obj, const std::string& key, const std::string& where) {
  if (!obj.contains(key)) fail(where, fmt::format("missing field '{}' (expected a string)", key));
  if (!obj.at(key).is_string()) fail(where, fmt::format("field '{}' must be a string, got {}", key, obj.at(key).dump()));
  return obj.at(key).get<std::string>();
}

Eigen::Vector3d vec3(const json& obj, const std::string& key, const std::string& where) {
  if (!obj.contains(key)) fail(where, fmt::format("missing field '{}' (expected [x, y, z])", key));
  const json& v = obj.at(key);
  if (!v.is_array() || v.size() != 3) fail(where, fmt::format("field '{}' must be an array of 3 numbers, got {}", key, v.dump()));
  Eigen::Vector3d out;
  for (int i = 0; i < 3; ++i) {
    const json& e = v.at(static_cast<size_t>(i));
    if (!e.is_number() || !std::isfinite(e.get<double>()))
      fail(where, fmt::format("field '{}' element {} must be a finite number, got {}", key, i, e.dump()));
    out[i] = e.get<double>();
  }
  return out;
}

}  // namespace

RobotModel model_from_json(const json& doc, const std::string& source) {
  if (!doc.is_object()) fail(source, fmt::format("expected a JSON object, got {}", doc.type_name()));
  reject_unknown_keys(doc, {"telearm_model", "name", "convention", "joints", "tool", "description"}, source);
  const double version = number(doc, "telearm_model", source);
  if (version != kFormatVersion)
    fail(source, fmt::format("field 'telearm_model' must be {} (the format version), got {}", kFormatVersion, version));
  const std::string name = string_field(doc, "name", source);
  const std::string conv = string_field(doc, "convention", source);
  DhConvention convention;
  if (conv == "dh_standard") convention = DhConvention::standard;
  else if (conv == "dh_modified") convention = DhConvention::modified;
  else fail(source, fmt::format("field 'convention' must be \"dh_standard\" or \"dh_modified\", got \"{}\"", conv));
  if (doc.contains("description") && !doc["description"].is_string())
    fail(source, "field 'description' must be a string");

  if (!doc.contains("joints") || !doc["joints"].is_array() || doc["joints"].empty())
    fail(source, "field 'joints' must be a non-empty array of joint objects");
  std::vector<RobotModel::DhJointSpec> rows;
  size_t index = 0;
  for (const json& j : doc["joints"]) {
    ++index;
    const std::string where = fmt::format("{}: joints[{}]", source, index - 1);
    if (!j.is_object()) fail(where, fmt::format("expected a joint object, got {}", j.dump()));
    RobotModel::DhJointSpec r;
    r.name = string_field(j, "name", where);
    const std::string where_named = fmt::format("{} ('{}')", where, r.name);
    const std::string type = string_field(j, "type", where_named);
    if (type == "revolute") r.type = JointType::revolute;
    else if (type == "prismatic") r.type = JointType::prismatic;
    else if (type == "fixed") r.type = JointType::fixed;
    else fail(where_named, fmt::format("field 'type' must be \"revolute\", \"prismatic\" or \"fixed\", got \"{}\"", type));

    r.dh.a_mm = number(j, "a_mm", where_named);
    r.dh.alpha_rad = number(j, "alpha_deg", where_named) * kDeg;
    r.dh.d_mm = number(j, "d_mm", where_named);
    r.dh.theta_offset_rad = number_or(j, "theta_deg", 0, where_named) * kDeg;
    if (r.type == JointType::revolute) {
      reject_unknown_keys(j, {"name", "type", "a_mm", "alpha_deg", "d_mm", "theta_deg", "min_deg", "max_deg", "home_deg", "max_velocity_deg_s"}, where_named);
      r.min = number(j, "min_deg", where_named) * kDeg;
      r.max = number(j, "max_deg", where_named) * kDeg;
      r.home = number_or(j, "home_deg", 0, where_named) * kDeg;
      r.max_velocity = number_or(j, "max_velocity_deg_s", 0, where_named) * kDeg;
    } else if (r.type == JointType::prismatic) {
      reject_unknown_keys(j, {"name", "type", "a_mm", "alpha_deg", "d_mm", "theta_deg", "min_mm", "max_mm", "home_mm", "max_velocity_mm_s"}, where_named);
      r.min = number(j, "min_mm", where_named);
      r.max = number(j, "max_mm", where_named);
      r.home = number_or(j, "home_mm", 0, where_named);
      r.max_velocity = number_or(j, "max_velocity_mm_s", 0, where_named);
    } else {
      reject_unknown_keys(j, {"name", "type", "a_mm", "alpha_deg", "d_mm", "theta_deg", "value_deg"}, where_named);
      r.fixed_value = number(j, "value_deg", where_named) * kDeg;
    }
    if (r.type != JointType::fixed && r.min > r.max)
      fail(where_named, fmt::format("limits must satisfy min <= max, got min {} > max {}",
                                    j.contains("min_deg") ? j["min_deg"].dump() : j["min_mm"].dump(),
                                    j.contains("max_deg") ? j["max_deg"].dump() : j["max_mm"].dump()));
    rows.push_back(r);
  }

  Eigen::Isometry3d T_flange_tool = Eigen::Isometry3d::Identity();
  if (doc.contains("tool")) {
    const json& t = doc["tool"];
    const std::string where = source + ": tool";
    if (!t.is_object()) fail(where, "expected an object {\"xyz_mm\": [x,y,z], \"rpy_deg\": [r,p,y]}");
    reject_unknown_keys(t, {"xyz_mm", "rpy_deg"}, where);
    const Eigen::Vector3d xyz = t.contains("xyz_mm") ? vec3(t, "xyz_mm", where) : Eigen::Vector3d::Zero();
    const Eigen::Vector3d rpy = t.contains("rpy_deg") ? Eigen::Vector3d(vec3(t, "rpy_deg", where) * kDeg) : Eigen::Vector3d::Zero();
    T_flange_tool.translation() = xyz;
    // URDF's rpy: R = Rz(yaw) Ry(pitch) Rx(roll).
    T_flange_tool.linear() = (Eigen::AngleAxisd(rpy[2], Eigen::Vector3d::UnitZ()) *
                              Eigen::AngleAxisd(rpy[1], Eigen::Vector3d::UnitY()) *
                              Eigen::AngleAxisd(rpy[0], Eigen::Vector3d::UnitX())).toRotationMatrix();
  }
  return RobotModel::from_dh(name, convention, rows, T_flange_tool);
}

json model_to_json(const RobotModel& model) {
  if (!model.dh_convention())
    throw std::invalid_argument(fmt::format("model '{}' was not built from DH rows; it cannot be saved as a telearm model file", model.name()));
  json doc;
  doc["telearm_model"] = kFormatVersion;
  doc["name"] = model.name();
  doc["convention"] = *model.dh_convention() == DhConvention::standard ? "dh_standard" : "dh_modified";
  json joints = json::array();
  for (const Joint& jt : model.joints()) {
    json j;
    j["name"] = jt.name;
    const DhRow dh = jt.dh.value_or(DhRow{});
    j["a_mm"] = dh.a_mm;
    j["alpha_deg"] = dh.alpha_rad / kDeg;
    j["d_mm"] = dh.d_mm;
    j["theta_deg"] = dh.theta_offset_rad / kDeg;
    switch (jt.type) {
      case JointType::revolute:
        j["type"] = "revolute";
        j["min_deg"] = jt.min / kDeg;
        j["max_deg"] = jt.max / kDeg;
        j["home_deg"] = jt.home / kDeg;
        j["max_velocity_deg_s"] = jt.max_velocity / kDeg;
        break;
      case JointType::prismatic:
        j["type"] = "prismatic";
        j["min_mm"] = jt.min;
        j["max_mm"] = jt.max;
        j["home_mm"] = jt.home;
        j["max_velocity_mm_s"] = jt.max_velocity;
        break;
      case JointType::fixed:
        j["type"] = "fixed";
        j["value_deg"] = jt.fixed_value / kDeg;
        break;
    }
    joints.push_back(j);
  }
  doc["joints"] = joints;
  if (!model.tool_is_identity()) {
    const Eigen::Isometry3d& T = model.T_flange_tool();
    const Eigen::Matrix3d& R = T.linear();
    // Inverse of URDF rpy (Rz Ry Rx).
    const double pitch = std::atan2(-R(2, 0), std::hypot(R(0, 0), R(1, 0)));
    const double yaw = std::atan2(R(1, 0), R(0, 0));
    const double roll = std::atan2(R(2, 1), R(2, 2));
    doc["tool"] = {{"xyz_mm", {T.translation().x(), T.translation().y(), T.translation().z()}},
                   {"rpy_deg", {roll / kDeg, pitch / kDeg, yaw / kDeg}}};
  }
  return doc;
}

RobotModel load_model_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(fmt::format("cannot open model file '{}': expected a readable JSON file", path));
  json doc;
  try {
    doc = json::parse(in);
  } catch (const json::parse_error& e) {
    throw std::invalid_argument(fmt::format("{}: not valid JSON ({})", path, e.what()));
  }
  return model_from_json(doc, path);
}

void save_model_file(const RobotModel& model, const std::string& path) {
  std::ofstream out(path);
  if (!out) throw std::runtime_error(fmt::format("cannot write model file '{}'", path));
  out << model_to_json(model).dump(2) << "\n";
  if (!out) throw std::runtime_error(fmt::format("writing model file '{}' failed", path));
}

RobotModel load_model(const std::string& name_or_path) { return load_model(name_or_path, UrdfChainSelection{}); }

RobotModel load_model(const std::string& name_or_path, const UrdfChainSelection& chain) {
  if (const std::string urdf = model_urdf_path(name_or_path); !urdf.empty()) return load_urdf_model(urdf, chain);
  if (!chain.base_link.empty() || !chain.tip_link.empty())
    throw std::invalid_argument(fmt::format("--base/--tip choose a chain in a URDF model; '{}' is not a .urdf file or a URDF "
                                            "built-in (so101)", name_or_path));
  for (const std::string& n : builtin_model_names())
    if (n == name_or_path) return builtin_model(n);
  if (name_or_path.find('/') == std::string::npos && name_or_path.find('.') == std::string::npos)
    return builtin_model(name_or_path);  // throws with the list of known names
  return load_model_file(name_or_path);
}

std::string model_urdf_path(const std::string& name_or_path) {
  if (is_urdf_path(name_or_path)) return name_or_path;
  return builtin_model_urdf_path(name_or_path);
}

}  // namespace telearm
