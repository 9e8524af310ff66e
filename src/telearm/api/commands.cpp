#include "telearm/api/commands.hpp"

#include <fmt/format.h>

#include <array>
#include <cmath>
#include <type_traits>
#include <utility>

namespace telearm::api {
namespace {

using nlohmann::json;

// Readers of fields check() has already checked: kinds and ranges hold here.
double number(const json& m, const char* name, double fallback) {
  const auto it = m.find(name);
  return it == m.end() ? fallback : it->get<double>();
}
std::optional<double> maybe_number(const json& m, const char* name) {
  const auto it = m.find(name);
  return it == m.end() ? std::nullopt : std::optional<double>(it->get<double>());
}
std::vector<double> numbers(const json& m, const char* name) { return m.at(name).get<std::vector<double>>(); }
Vec3 vec3(const json& m, const char* name) {
  const json& v = m.at(name);
  return {v[0].get<double>(), v[1].get<double>(), v[2].get<double>()};
}
std::string string(const json& m, const char* name) { return m.at(name).get<std::string>(); }
std::optional<std::string> maybe_string(const json& m, const char* name) {
  const auto it = m.find(name);
  return it == m.end() ? std::nullopt : std::optional<std::string>(it->get<std::string>());
}
/// The index of a choice field's value among the spec's choices (check() made sure it is one).
template <class Enum>
std::optional<Enum> choice(const MessageSpec& spec, const json& m, std::string_view name) {
  const auto it = m.find(std::string(name));
  if (it == m.end()) return std::nullopt;
  for (const FieldSpec& f : spec.fields) {
    if (f.name != name) continue;
    const std::string& v = it->get_ref<const std::string&>();
    for (std::size_t i = 0; i < f.choices.size(); ++i)
      if (f.choices[i] == v) return static_cast<Enum>(i);
  }
  throw std::logic_error(fmt::format("{}: \"{}\" is not a choice field of the registry", spec.type, name));
}

// One reader per message: fills the struct from the checked JSON.
void read(const MessageSpec&, const json& m, Hello& c) {
  if (const auto a = maybe_number(m, "api")) c.api = static_cast<int>(*a);
}
void read(const MessageSpec& s, const json& m, Lease& c) { c.action = *choice<LeaseAction>(s, m, "action"); }
void read(const MessageSpec& s, const json& m, SetMode& c) { c.mode = *choice<ModeName>(s, m, "mode"); }
void read(const MessageSpec&, const json& m, JointTarget& c) { c.deg = numbers(m, "deg"); }
void read(const MessageSpec&, const json& m, JointJog& c) { c.deg_s = numbers(m, "deg_s"); }
void read(const MessageSpec&, const json& m, ToolPose& c) {
  c.position_mm = vec3(m, "position_mm");
  c.zyx_deg = vec3(m, "zyx_deg");
}
void read(const MessageSpec& s, const json& m, ToolTwist& c) {
  c.linear_mm_s = vec3(m, "linear_mm_s");
  c.angular_deg_s = vec3(m, "angular_deg_s");
  c.frame = choice<TwistFrame>(s, m, "frame").value_or(TwistFrame::base);
}
void read(const MessageSpec&, const json& m, Gripper& c) { c.open = number(m, "open", 0); }
void read(const MessageSpec&, const json& m, SceneSet& c) { c.scene = m.at("scene"); }
void read(const MessageSpec&, const json& m, SceneAdd& c) { c.item = m.at("item"); }
void read(const MessageSpec&, const json& m, SceneUpdate& c) {
  c.item_id = string(m, "item_id");
  c.item = m.at("item");
}
void read(const MessageSpec&, const json& m, SceneRemove& c) { c.item_id = string(m, "item_id"); }
void read(const MessageSpec& s, const json& m, WaypointAdd& c) { c.space = choice<Space>(s, m, "space").value_or(Space::joint); }
void read(const MessageSpec&, const json& m, WaypointsSet& c) { c.waypoints = m.at("waypoints"); }
void read(const MessageSpec& s, const json& m, Play& c) {
  c.speed = number(m, "speed", 1);
  c.space = choice<Space>(s, m, "space");
}
void read(const MessageSpec&, const json& m, Grasp& c) { c.item_id = maybe_string(m, "item_id"); }
void read(const MessageSpec& s, const json& m, Record& c) {
  c.action = *choice<RecordAction>(s, m, "action");
  c.note = maybe_string(m, "note").value_or("");
}
void read(const MessageSpec&, const json& m, Replay& c) {
  c.session = m.at("session").get<std::int64_t>();
  c.speed = number(m, "speed", 1);
}
template <class C>
void read_calibration_record(const json& m, C& c) {
  c.joint = m.at("joint").get<int>();
  c.ref_deg = m.at("ref_deg").get<double>();
  c.servo_deg = maybe_number(m, "servo_deg");
}
void read(const MessageSpec&, const json& m, CalibrationRecord& c) { read_calibration_record(m, c); }
void read(const MessageSpec&, const json& m, CalibrationRecordOffset& c) { read_calibration_record(m, c); }
void read(const MessageSpec&, const json& m, CalibrationClear& c) { c.joint = m.at("joint").get<int>(); }
void read(const MessageSpec& s, const json& m, PlanPath& c) {
  const bool joints = m.contains("joints_deg"), position = m.contains("position_mm"), orientation = m.contains("zyx_deg");
  if (joints == (position || orientation))
    throw std::invalid_argument(joints ? "plan: expected one goal, \"joints_deg\" or \"position_mm\" + \"zyx_deg\", got both"
                                       : "plan: expected a goal, \"joints_deg\" or \"position_mm\" + \"zyx_deg\", got neither");
  if (position != orientation)
    throw std::invalid_argument(fmt::format("plan: a pose goal needs both \"position_mm\" and \"zyx_deg\", got only \"{}\"", position ? "position_mm" : "zyx_deg"));
  if (joints) c.joints_deg = numbers(m, "joints_deg");
  if (position) {
    c.position_mm = vec3(m, "position_mm");
    c.zyx_deg = vec3(m, "zyx_deg");
  }
  c.algorithm = choice<PlanAlgorithm>(s, m, "algorithm").value_or(PlanAlgorithm::rrt_connect);
  c.time_budget_s = number(m, "time_budget_s", 1);
  if (const auto it = m.find("seed"); it != m.end()) c.seed = it->get<std::int64_t>();
}
void read(const MessageSpec&, const json& m, IkBranches& c) {
  c.position_mm = vec3(m, "position_mm");
  c.zyx_deg = vec3(m, "zyx_deg");
}
void read(const MessageSpec&, const json& m, CspaceSlice& c) {
  const json& j = m.at("joints");
  int idx[2] = {0, 0};
  for (std::size_t k = 0; k < 2; ++k) {
    const double v = j[k].get<double>();
    if (!(v == std::floor(v) && v >= 0 && v < 64))
      throw std::invalid_argument(fmt::format("cspace_slice: \"joints\"[{}]: expected a joint index (an integer >= 0), got {}", k, v));
    idx[k] = static_cast<int>(v);
  }
  if (idx[0] == idx[1]) throw std::invalid_argument(fmt::format("cspace_slice: \"joints\": expected two different joints, got [{}, {}]", idx[0], idx[1]));
  c.joint_x = idx[0];
  c.joint_y = idx[1];
  c.cells = static_cast<int>(number(m, "cells", 48));
  if (m.contains("fixed_deg")) c.fixed_deg = numbers(m, "fixed_deg");
}
void read(const MessageSpec& s, const json& m, InputSelect& c) {
  c.source = *choice<InputSourceName>(s, m, "source");
  c.mapping = choice<InputMapping>(s, m, "mapping");
  if (!c.mapping) return;
  const bool leader_mapping = *c.mapping == InputMapping::absolute || *c.mapping == InputMapping::relative;
  const std::string source = m.at("source").get<std::string>(), mapping = m.at("mapping").get<std::string>();
  switch (c.source) {
    case InputSourceName::leader:
      if (!leader_mapping)
        throw std::invalid_argument(fmt::format("input_select: \"mapping\": the leader's are absolute or relative, got \"{}\"", mapping));
      break;
    case InputSourceName::imu:
    case InputSourceName::phone:
      if (leader_mapping)
        throw std::invalid_argument(fmt::format("input_select: \"mapping\": the {}'s are orientation or tilt, got \"{}\"", source, mapping));
      break;
    case InputSourceName::browser:
      throw std::invalid_argument(fmt::format("input_select: \"mapping\": the browser has none, got \"{}\"", mapping));
  }
}
void read(const MessageSpec&, const json& m, Clutch& c) { c.engaged = m.at("engaged").get<bool>(); }
void read(const MessageSpec& s, const json& m, InputScale& c) {
  c.source = *choice<InputSourceName>(s, m, "source");
  c.scale = number(m, "scale", 1);
}
void read(const MessageSpec&, const json& m, InputSample& c) {
  c.source = InputSourceName::phone;  // the registry's only choice
  const std::vector<double> q = numbers(m, "orientation_wxyz");
  const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (!(std::abs(norm - 1) <= 0.05))
    throw std::invalid_argument(fmt::format("input_sample: \"orientation_wxyz\": expected a unit quaternion (norm 1 ± 0.05), got norm {:.3f}", norm));
  for (std::size_t i = 0; i < 4; ++i) c.orientation_wxyz[i] = q[i];  // as sent (the hub normalises): encode gives it back
  c.deadman = m.at("deadman").get<bool>();
}
void read(const MessageSpec&, const json& m, Wait& c) { c.s = number(m, "s", 0); }
void read(const MessageSpec& s, const json& m, WaitUntil& c) {
  c.state = choice<StateName>(s, m, "state");
  c.timeout_s = number(m, "timeout_s", 10);
  if (const auto it = m.find("settled"); it != m.end()) {
    if (!it->get<bool>()) throw std::invalid_argument("wait_until: \"settled\": expected true (or leave it out), got false");
    c.settled = true;
  }
  if (!c.state && !c.settled) throw std::invalid_argument("wait_until: expected \"state\" or \"settled\":true, got neither");
}
// Messages without fields.
template <class C>
void read(const MessageSpec&, const json&, C&) {}

template <std::size_t I>
Command make(const MessageSpec& spec, const json& m) {
  std::variant_alternative_t<I, Command> c;
  read(spec, m, c);
  return Command(std::in_place_index<I>, std::move(c));
}

using Maker = Command (*)(const MessageSpec&, const json&);
template <std::size_t... I>
constexpr std::array<Maker, sizeof...(I)> makers(std::index_sequence<I...>) {
  return {&make<I>...};
}
constexpr auto kMakers = makers(std::make_index_sequence<std::variant_size_v<Command>>{});

template <std::size_t... I>
std::vector<std::string_view> types(std::index_sequence<I...>) {
  return {std::variant_alternative_t<I, Command>::kType...};
}

/// The registry index of each alternative, checked once: the registry and the variant must
/// list the same messages in the same order (a mismatch is a programming error, caught by the
/// first decode in any test).
std::size_t registry_index(std::string_view type) {
  static const bool consistent = [] {
    const auto names = command_types();
    const auto specs = messages();
    if (names.size() != specs.size()) return false;
    for (std::size_t i = 0; i < names.size(); ++i)
      if (names[i] != specs[i].type) return false;
    return true;
  }();
  if (!consistent) throw std::logic_error("api::Command and the message registry list different messages (src/telearm/api)");
  const auto specs = messages();
  for (std::size_t i = 0; i < specs.size(); ++i)
    if (specs[i].type == type) return i;
  return specs.size();
}

// One writer per message (the readers' inverse).
json arr(const Vec3& v) { return json::array({v.x, v.y, v.z}); }
const char* name(LeaseAction a) { return a == LeaseAction::take ? "take" : "release"; }
const char* name(Space s) { return s == Space::joint ? "joint" : "task"; }
void write(const Hello& c, json& m) {
  if (c.api) m["api"] = *c.api;
}
void write(const Lease& c, json& m) { m["action"] = name(c.action); }
void write(const SetMode& c, json& m) { m["mode"] = to_string(c.mode); }
void write(const JointTarget& c, json& m) { m["deg"] = c.deg; }
void write(const JointJog& c, json& m) { m["deg_s"] = c.deg_s; }
void write(const ToolPose& c, json& m) {
  m["position_mm"] = arr(c.position_mm);
  m["zyx_deg"] = arr(c.zyx_deg);
}
void write(const ToolTwist& c, json& m) {
  m["linear_mm_s"] = arr(c.linear_mm_s);
  m["angular_deg_s"] = arr(c.angular_deg_s);
  m["frame"] = c.frame == TwistFrame::base ? "base" : "tool";
}
void write(const Gripper& c, json& m) { m["open"] = c.open; }
void write(const SceneSet& c, json& m) { m["scene"] = c.scene; }
void write(const SceneAdd& c, json& m) { m["item"] = c.item; }
void write(const SceneUpdate& c, json& m) {
  m["item_id"] = c.item_id;
  m["item"] = c.item;
}
void write(const SceneRemove& c, json& m) { m["item_id"] = c.item_id; }
void write(const WaypointAdd& c, json& m) { m["space"] = name(c.space); }
void write(const WaypointsSet& c, json& m) { m["waypoints"] = c.waypoints; }
void write(const Play& c, json& m) {
  m["speed"] = c.speed;
  if (c.space) m["space"] = name(*c.space);
}
void write(const Grasp& c, json& m) {
  if (c.item_id) m["item_id"] = *c.item_id;
}
void write(const Record& c, json& m) {
  m["action"] = c.action == RecordAction::start ? "start" : "stop";
  if (!c.note.empty()) m["note"] = c.note;
}
void write(const Replay& c, json& m) {
  m["session"] = c.session;
  m["speed"] = c.speed;
}
template <class C>
void write_calibration_record(const C& c, json& m) {
  m["joint"] = c.joint;
  m["ref_deg"] = c.ref_deg;
  if (c.servo_deg) m["servo_deg"] = *c.servo_deg;
}
void write(const CalibrationRecord& c, json& m) { write_calibration_record(c, m); }
void write(const CalibrationRecordOffset& c, json& m) { write_calibration_record(c, m); }
void write(const CalibrationClear& c, json& m) { m["joint"] = c.joint; }
void write(const PlanPath& c, json& m) {
  if (c.joints_deg) m["joints_deg"] = *c.joints_deg;
  if (c.position_mm) m["position_mm"] = arr(*c.position_mm);
  if (c.zyx_deg) m["zyx_deg"] = arr(*c.zyx_deg);
  m["algorithm"] = to_string(c.algorithm);
  m["time_budget_s"] = c.time_budget_s;
  m["seed"] = c.seed;
}
void write(const IkBranches& c, json& m) {
  m["position_mm"] = arr(c.position_mm);
  m["zyx_deg"] = arr(c.zyx_deg);
}
void write(const CspaceSlice& c, json& m) {
  m["joints"] = json::array({c.joint_x, c.joint_y});
  m["cells"] = c.cells;
  if (c.fixed_deg) m["fixed_deg"] = *c.fixed_deg;
}
const char* name(InputSourceName n) {
  switch (n) {
    case InputSourceName::browser: return "browser";
    case InputSourceName::leader: return "leader";
    case InputSourceName::imu: return "imu";
    case InputSourceName::phone: return "phone";
  }
  return "browser";
}
void write(const InputSelect& c, json& m) {
  m["source"] = name(c.source);
  if (c.mapping) {
    switch (*c.mapping) {
      case InputMapping::absolute: m["mapping"] = "absolute"; break;
      case InputMapping::relative: m["mapping"] = "relative"; break;
      case InputMapping::orientation: m["mapping"] = "orientation"; break;
      case InputMapping::tilt: m["mapping"] = "tilt"; break;
    }
  }
}
void write(const Clutch& c, json& m) { m["engaged"] = c.engaged; }
void write(const InputScale& c, json& m) {
  m["source"] = name(c.source);
  m["scale"] = c.scale;
}
void write(const InputSample& c, json& m) {
  m["source"] = name(c.source);
  m["orientation_wxyz"] = c.orientation_wxyz;
  m["deadman"] = c.deadman;
}
void write(const Wait& c, json& m) { m["s"] = c.s; }
void write(const WaitUntil& c, json& m) {
  if (c.state) m["state"] = to_string(*c.state);
  if (c.settled) m["settled"] = true;
  m["timeout_s"] = c.timeout_s;
}
template <class C>
void write(const C&, json&) {}

}  // namespace

json encode(const Command& c) {
  return std::visit(
      [](const auto& x) {
        json m = {{"type", std::string(std::remove_cvref_t<decltype(x)>::kType)}};
        write(x, m);
        return m;
      },
      c);
}

std::vector<std::string_view> command_types() { return types(std::make_index_sequence<std::variant_size_v<Command>>{}); }

const MessageSpec& spec_of(const Command& c) { return messages()[c.index()]; }

bool is_operator_event(const Command& c) noexcept {
  return std::visit([](const auto& x) {
    if constexpr (requires { std::remove_cvref_t<decltype(x)>::kEvent; }) return std::remove_cvref_t<decltype(x)>::kEvent;
    else return false;
  }, c);
}

Message decode(const json& m, int dof) {
  if (!m.is_object()) throw DecodeError(fmt::format("expected a JSON object with a \"type\", got {}", shown(m)), nullptr);
  json id = nullptr;
  if (const auto it = m.find("id"); it != m.end() && (it->is_string() || it->is_number())) id = *it;
  const auto t = m.find("type");
  if (t == m.end() || !t->is_string())
    throw DecodeError(fmt::format("expected a string field \"type\" (docs/api.md lists the messages), got {}", t == m.end() ? "none" : shown(*t)), id);
  const std::string& type = t->get_ref<const std::string&>();
  const std::size_t index = registry_index(type);
  if (index >= messages().size()) throw DecodeError(fmt::format("unknown message type {} (docs/api.md lists the messages)", shown(*t)), id);
  const MessageSpec& spec = messages()[index];
  Message out;
  out.spec = &spec;
  if (spec.any_fields) {
    // The e-stop: any id is echoed as it came; nothing else about it is checked.
    if (const auto it = m.find("id"); it != m.end()) out.id = *it;
    out.command = kMakers[index](spec, m);
    out.raw = m;
    return out;
  }
  try {
    check(spec, m, dof);
    out.command = kMakers[index](spec, m);
  } catch (const std::invalid_argument& e) {
    throw DecodeError(e.what(), id);
  }
  out.id = std::move(id);
  if (const auto it = m.find("t_s"); it != m.end()) out.t_s = it->get<double>();
  if (const auto it = m.find("seq"); it != m.end()) out.seq = it->get<std::uint64_t>();
  if (const auto it = m.find("t_client_ms"); it != m.end()) out.t_client_ms = it->get<double>();
  if (const auto it = m.find("ttl_ms"); it != m.end()) out.ttl_ms = it->get<double>();
  out.raw = m;
  return out;
}

const char* to_string(ModeName m) noexcept {
  switch (m) {
    case ModeName::direct: return "direct";
    case ModeName::inverse: return "inverse";
    case ModeName::restricted: return "restricted";
    case ModeName::constrained: return "constrained";
    case ModeName::trajectory: return "trajectory";
    case ModeName::planned: return "planned";
  }
  return "?";
}

const char* to_string(PlanAlgorithm a) noexcept {
  switch (a) {
    case PlanAlgorithm::rrt_connect: return "rrt_connect";
    case PlanAlgorithm::rrt_star: return "rrt_star";
    case PlanAlgorithm::prm: return "prm";
    case PlanAlgorithm::kpiece: return "kpiece";
  }
  return "?";
}

const char* to_string(StateName s) noexcept {
  switch (s) {
    case StateName::connecting: return "CONNECTING";
    case StateName::idle: return "IDLE";
    case StateName::armed: return "ARMED";
    case StateName::moving: return "MOVING";
    case StateName::hold: return "HOLD";
    case StateName::estop: return "ESTOP";
    case StateName::link_lost: return "LINK_LOST";
  }
  return "?";
}

}  // namespace telearm::api
