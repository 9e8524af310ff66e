#include "telearm/api/messages.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace telearm::api {
namespace {

using nlohmann::json;

// Field constructors: the table below reads like docs/api.md's.
FieldSpec number(std::string_view name, double lo, double hi, bool required = true, std::string_view doc = {}) {
  return {name, FieldKind::number, required, lo, hi, {}, 0, doc};
}
FieldSpec integer(std::string_view name, double lo, double hi, bool required = true, std::string_view doc = {}) {
  return {name, FieldKind::integer, required, lo, hi, {}, 0, doc};
}
FieldSpec joint_index(std::string_view name) { return {name, FieldKind::integer, true, 0, -1, {}, 0, "joint index, 0..dof-1"}; }
FieldSpec string(std::string_view name, int max_length, bool required = true, std::string_view doc = {}) {
  return {name, FieldKind::string, required, 1, static_cast<double>(max_length), {}, 0, doc};
}
FieldSpec boolean(std::string_view name, bool required = true) { return {name, FieldKind::boolean, required, 0, 0, {}, 0, {}}; }
FieldSpec choice(std::string_view name, std::vector<std::string_view> choices, bool required = true) {
  return {name, FieldKind::choice, required, 0, 0, std::move(choices), 0, {}};
}
FieldSpec per_joint(std::string_view name, double bound, std::string_view doc) { return {name, FieldKind::numbers, true, 0, bound, {}, 0, doc}; }
FieldSpec vec3(std::string_view name, double bound, std::string_view doc = {}) { return {name, FieldKind::numbers, true, 0, bound, {}, 3, doc}; }
FieldSpec object(std::string_view name, std::string_view doc) { return {name, FieldKind::object, true, 0, 0, {}, 0, doc}; }
FieldSpec array(std::string_view name, int max_items, std::string_view doc) { return {name, FieldKind::array, true, 0, 0, {}, max_items, doc}; }

constexpr double kSpeedMin = 0.05, kSpeedMax = 2;
const std::vector<std::string_view> kModes = {"direct", "inverse", "restricted", "constrained", "trajectory", "planned"};
const std::vector<std::string_view> kInputSources = {"browser", "leader", "imu", "phone"};
const std::vector<std::string_view> kStates = {"CONNECTING", "IDLE", "ARMED", "MOVING", "HOLD", "ESTOP", "LINK_LOST"};

// The vocabulary. Order and wording follow docs/api.md's "Messages to the station" table.
const std::vector<MessageSpec>& table() {
  static const std::vector<MessageSpec> t = {
      {"hello", false, true, Runs::server, {integer("api", 1, 1, false)}, "replies welcome (also sent unasked on connect)"},
      {"heartbeat", false, true, Runs::server, {}, "keeps the lease; replies ok"},
      {"lease", false, false, Runs::server, {choice("action", {"take", "release"})}, "take or release the control lease"},
      {"estop", false, false, Runs::urgent, {}, "latched e-stop, on the device and in the station", true},
      {"reset", true, false, Runs::device, {}, "leaves ESTOP / LINK_LOST for IDLE (never arms)"},
      {"arm", true, false, Runs::device, {}, "arm the device"},
      {"disarm", true, false, Runs::device, {}, "disarm the device (it holds its pulses)"},
      {"mode", true, false, Runs::inline_, {choice("mode", kModes)}, "the operating mode"},
      {"joint_target", true, false, Runs::inline_, {per_joint("deg", 0, "one angle per joint, within the joint ranges")}, "move there (direct)"},
      {"joint_jog", true, false, Runs::inline_, {per_joint("deg_s", 360, "joint velocities")}, "joint velocities, held until the next input or stale"},
      {"tool_pose", true, false, Runs::inline_, {vec3("position_mm", 10000), vec3("zyx_deg", 0)}, "move the tool there"},
      {"tool_twist", true, false, Runs::inline_,
       {vec3("linear_mm_s", 1000), vec3("angular_deg_s", 360), choice("frame", {"base", "tool"}, false)},
       "tool velocity, held until the next input or stale"},
      {"stop", true, false, Runs::inline_, {}, "decelerate to HOLD (also stops a playing trajectory)"},
      {"gripper", true, false, Runs::inline_, {number("open", 0, 1)}, "gripper between closed (0) and open (1)"},
      {"scene_set", true, false, Runs::inline_, {object("scene", "a scene document")}, "replace the whole scene"},
      {"scene_add", true, false, Runs::inline_, {object("item", "a scene item")}, "add one item; the reply has item_id"},
      {"scene_update", true, false, Runs::inline_, {string("item_id", 64), object("item", "a scene item")}, "replace one item"},
      {"scene_remove", true, false, Runs::inline_, {string("item_id", 64)}, "remove one item"},
      {"waypoint_add", true, false, Runs::inline_, {choice("space", {"joint", "task"}, false)}, "append the current commanded pose"},
      {"waypoints_set", true, false, Runs::inline_, {array("waypoints", 1000, "[{deg}] or [{position_mm, zyx_deg}]")}, "replace the list"},
      {"waypoints_clear", true, false, Runs::inline_, {}, "clear the list"},
      {"play", true, false, Runs::inline_,
       {number("speed", kSpeedMin, kSpeedMax, false), choice("space", {"joint", "task"}, false)},
       "play the waypoints (mode becomes trajectory)"},
      {"pause", true, false, Runs::inline_, {}, "pause the trajectory"},
      {"resume", true, false, Runs::inline_, {}, "resume the trajectory"},
      {"grasp", true, false, Runs::inline_, {string("item_id", 64, false)}, "grasp the nearest object (or that one)"},
      {"release", true, false, Runs::inline_, {}, "release the grasped object where it is"},
      {"record", true, false, Runs::inline_, {choice("action", {"start", "stop"}), string("note", 1000, false)}, "recording into the station's database"},
      {"sessions", false, true, Runs::storage, {}, "list the recorded sessions"},
      {"replay", true, false, Runs::storage, {integer("session", 1, 9.0e15), number("speed", kSpeedMin, kSpeedMax, false)},
       "drive the arm along a recorded session's commanded q"},
      {"calibration_get", false, true, Runs::inline_, {}, "the running calibration, the procedure and the save path"},
      {"calibration_record", true, false, Runs::inline_,
       {joint_index("joint"), number("ref_deg", -360, 360), number("servo_deg", 0, 180, false)}, "record a reference angle"},
      {"calibration_record_offset", true, false, Runs::inline_,
       {joint_index("joint"), number("ref_deg", -360, 360), number("servo_deg", 0, 180, false)}, "v1: the joint's offset from one reference"},
      {"calibration_clear", true, false, Runs::inline_, {joint_index("joint")}, "forget the joint's references"},
      {"calibration_save", true, false, Runs::storage, {}, "write the pending calibration"},
      {"plan", true, false, Runs::planner,
       {{"joints_deg", FieldKind::numbers, false, 0, 360, {}, 0, "goal: one angle per joint"},
        {"position_mm", FieldKind::numbers, false, 0, 10000, {}, 3, "goal: the tool's position (with zyx_deg)"},
        {"zyx_deg", FieldKind::numbers, false, 0, 0, {}, 3, "goal: the tool's orientation (with position_mm)"},
        choice("algorithm", {"rrt_connect", "rrt_star", "prm", "kpiece"}, false), number("time_budget_s", 0.01, 10, false),
        integer("seed", 0, 2147483647, false)},
       "plan a collision-free path from the commanded joints (nothing moves)"},
      {"execute", true, false, Runs::planner, {}, "run the last plan (re-checked against the scene first)"},
      {"ik_branches", false, true, Runs::planner, {vec3("position_mm", 10000), vec3("zyx_deg", 0)},
       "every IK solution of a tool pose, each checked for collisions"},
      {"cspace_slice", false, true, Runs::planner,
       {{"joints", FieldKind::numbers, true, 0, 0, {}, 2, "the two joint indices [x, y]"}, integer("cells", 8, 128, false),
        {"fixed_deg", FieldKind::numbers, false, 0, 360, {}, 0, "the other joints' angles (default: the commanded ones)"}},
       "collision map over two joints, the others fixed"},
      {"input_select", true, false, Runs::inline_,
       {choice("source", kInputSources), choice("mapping", {"absolute", "relative", "orientation", "tilt"}, false)},
       "which input source drives the arm (docs/input.md); disengages the clutch"},
      {"clutch", true, false, Runs::inline_, {boolean("engaged")}, "engage or disengage the selected device source"},
      {"input_scale", true, false, Runs::inline_, {choice("source", kInputSources), number("scale", kInputScaleMin, kInputScaleMax)},
       "a source's motion scale"},
      {"input_sample", true, false, Runs::inline_,
       {choice("source", {"phone"}), {"orientation_wxyz", FieldKind::numbers, true, 0, 1.05, {}, 4, "the device's unit quaternion, w first"},
        boolean("deadman")},
       "the phone's orientation and its hold-to-move button"},
      {"wait", true, true, Runs::script, {number("s", 0, 3600)}, "script only: keep running, emitting states"},
      {"wait_until", true, true, Runs::script,
       {choice("state", kStates, false), boolean("settled", false), number("timeout_s", 0, 3600, false)},
       "script only: wait for a state or for rest"},
  };
  return t;
}

[[noreturn]] void fail(std::string_view type, std::string_view field, const std::string& what) {
  throw std::invalid_argument(fmt::format("{}: \"{}\": {}", type, field, what));
}

std::string join(const std::vector<std::string_view>& v, std::string_view sep) {
  std::string out;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (i) out += sep;
    out += v[i];
  }
  return out;
}

void check_field(std::string_view type, const FieldSpec& f, const json& v, int dof) {
  switch (f.kind) {
    case FieldKind::number: {
      if (!v.is_number()) fail(type, f.name, fmt::format("expected a number, got {}", shown(v)));
      const double d = v.get<double>();
      if (!std::isfinite(d)) fail(type, f.name, "expected a finite number");
      if (!(d >= f.lo && d <= f.hi)) fail(type, f.name, fmt::format("expected a number in [{}, {}], got {}", f.lo, f.hi, d));
      return;
    }
    case FieldKind::integer: {
      const double hi = f.hi < 0 ? dof - 1 : f.hi;
      if (!v.is_number_integer()) fail(type, f.name, fmt::format("expected an integer, got {}", shown(v)));
      const double d = v.is_number_unsigned() ? static_cast<double>(v.get<std::uint64_t>()) : static_cast<double>(v.get<std::int64_t>());
      if (!(d >= f.lo && d <= hi)) fail(type, f.name, fmt::format("expected an integer in [{}, {}], got {}", f.lo, hi, v.dump()));
      return;
    }
    case FieldKind::string: {
      if (!v.is_string()) fail(type, f.name, fmt::format("expected a string, got {}", shown(v)));
      const std::size_t n = v.get_ref<const std::string&>().size();
      if (n < f.lo || n > f.hi) fail(type, f.name, fmt::format("expected {}..{} characters, got {}", f.lo, f.hi, n));
      return;
    }
    case FieldKind::boolean:
      if (!v.is_boolean()) fail(type, f.name, fmt::format("expected true or false, got {}", shown(v)));
      return;
    case FieldKind::choice: {
      const bool ok = v.is_string() && std::find(f.choices.begin(), f.choices.end(), v.get_ref<const std::string&>()) != f.choices.end();
      if (!ok) fail(type, f.name, fmt::format("expected one of {}, got {}", join(f.choices, " | "), v.is_string() ? "\"" + v.get<std::string>() + "\"" : shown(v)));
      return;
    }
    case FieldKind::numbers: {
      const std::size_t count = f.count > 0 ? static_cast<std::size_t>(f.count) : static_cast<std::size_t>(dof);
      if (!v.is_array() || v.size() != count)
        fail(type, f.name, fmt::format("expected an array of {} finite numbers, got {}", count, v.is_array() ? fmt::format("{} elements", v.size()) : shown(v)));
      for (std::size_t i = 0; i < count; ++i) {
        const json& e = v[i];
        if (!e.is_number() || !std::isfinite(e.get<double>()))
          throw std::invalid_argument(fmt::format("{}: \"{}\"[{}]: expected a finite number, got {}", type, f.name, i, shown(e)));
        if (f.hi > 0 && std::abs(e.get<double>()) > f.hi)
          throw std::invalid_argument(fmt::format("{}: \"{}\"[{}] = {} exceeds ±{}", type, f.name, i, e.get<double>(), f.hi));
      }
      return;
    }
    case FieldKind::object:
      if (!v.is_object()) fail(type, f.name, fmt::format("expected an object, got {}", shown(v)));
      return;
    case FieldKind::array:
      if (!v.is_array() || v.empty() || v.size() > static_cast<std::size_t>(f.count))
        fail(type, f.name, fmt::format("expected an array of 1..{} items, got {}", f.count, v.is_array() ? fmt::format("{} items", v.size()) : shown(v)));
      return;
  }
}

json field_schema(const FieldSpec& f, int dof) {
  json s;
  switch (f.kind) {
    case FieldKind::number: s = {{"type", "number"}, {"minimum", f.lo}, {"maximum", f.hi}}; break;
    case FieldKind::integer:
      s = {{"type", "integer"}, {"minimum", f.lo}};
      if (f.hi >= 0) s["maximum"] = f.hi;
      else if (dof > 0) s["maximum"] = dof - 1;
      else s["x-telearm-maximum"] = "dof-1";
      break;
    case FieldKind::string: s = {{"type", "string"}, {"minLength", f.lo}, {"maxLength", f.hi}}; break;
    case FieldKind::boolean: s = {{"type", "boolean"}}; break;
    case FieldKind::choice: {
      json e = json::array();
      for (auto c : f.choices) e.push_back(std::string(c));
      s = {{"type", "string"}, {"enum", e}};
      break;
    }
    case FieldKind::numbers: {
      json item = {{"type", "number"}};
      if (f.hi > 0) {
        item["minimum"] = -f.hi;
        item["maximum"] = f.hi;
      }
      s = {{"type", "array"}, {"items", item}};
      const int n = f.count > 0 ? f.count : dof;
      if (n > 0) s["minItems"] = s["maxItems"] = n;
      else s["x-telearm-items"] = "dof";
      break;
    }
    case FieldKind::object: s = {{"type", "object"}}; break;
    case FieldKind::array: s = {{"type", "array"}, {"minItems", 1}, {"maxItems", f.count}}; break;
  }
  if (!f.doc.empty()) s["description"] = std::string(f.doc);
  return s;
}

std::string ts_type(const FieldSpec& f) {
  switch (f.kind) {
    case FieldKind::number:
    case FieldKind::integer: return "number";
    case FieldKind::string: return "string";
    case FieldKind::boolean: return "boolean";
    case FieldKind::choice: {
      std::string out;
      for (std::size_t i = 0; i < f.choices.size(); ++i) out += (i ? " | '" : "'") + std::string(f.choices[i]) + "'";
      return out;
    }
    case FieldKind::numbers: return "number[]";
    case FieldKind::object: return "Record<string, unknown>";
    case FieldKind::array: return "Record<string, unknown>[]";
  }
  return "unknown";
}

std::string pascal(std::string_view type) {
  std::string out;
  bool up = true;
  for (char c : type) {
    if (c == '_') {
      up = true;
      continue;
    }
    out.push_back(up ? static_cast<char>(std::toupper(static_cast<unsigned char>(c))) : c);
    up = false;
  }
  return out;
}

}  // namespace

std::string shown(const json& v) {
  std::string s = v.dump(-1, ' ', false, json::error_handler_t::replace);
  if (s.size() > 40) {
    std::size_t cut = 37;
    while (cut > 0 && (static_cast<unsigned char>(s[cut]) & 0xC0) == 0x80) --cut;  // never half a character
    s = s.substr(0, cut) + "...";
  }
  return fmt::format("{} {}", v.type_name(), s);
}

const char* to_string(Runs r) noexcept {
  switch (r) {
    case Runs::server: return "server";
    case Runs::inline_: return "inline";
    case Runs::device: return "device";
    case Runs::storage: return "storage";
    case Runs::planner: return "planner";
    case Runs::urgent: return "urgent";
    case Runs::script: return "script";
  }
  return "?";
}

const char* to_string(FieldKind k) noexcept {
  switch (k) {
    case FieldKind::number: return "number";
    case FieldKind::integer: return "integer";
    case FieldKind::string: return "string";
    case FieldKind::boolean: return "boolean";
    case FieldKind::choice: return "choice";
    case FieldKind::numbers: return "numbers";
    case FieldKind::object: return "object";
    case FieldKind::array: return "array";
  }
  return "?";
}

std::span<const MessageSpec> messages() { return table(); }

const MessageSpec* find(std::string_view type) noexcept {
  for (const MessageSpec& m : table())
    if (m.type == type) return &m;
  return nullptr;
}

bool is_envelope_field(std::string_view name) noexcept {
  return name == "type" || name == "id" || name == "t_s" || name == "seq" || name == "t_client_ms" || name == "ttl_ms";
}

void check(const MessageSpec& spec, const json& m, int dof) {
  if (spec.any_fields) return;
  if (!m.is_object()) throw std::invalid_argument(fmt::format("{}: expected a JSON object, got {}", spec.type, shown(m)));
  for (auto item = m.begin(); item != m.end(); ++item) {
    const std::string& key = item.key();  // not a structured binding: lambdas below capture it
    const json& value = item.value();
    if (key == "id") {
      if (!value.is_string() && !value.is_number()) fail(spec.type, "id", fmt::format("expected a string or a number, got {}", shown(value)));
      continue;
    }
    if (key == "t_s") {
      if (!value.is_number() || !std::isfinite(value.get<double>()) || value.get<double>() < 0)
        fail(spec.type, "t_s", fmt::format("expected seconds since the script started (a number >= 0), got {}", shown(value)));
      continue;
    }
    // The input timing envelope (docs/api.md "Inputs over a real network"), checked by the server.
    if (key == "seq") {
      if (!value.is_number_unsigned() && !(value.is_number_integer() && value.get<std::int64_t>() >= 0))
        fail(spec.type, "seq", fmt::format("expected the client's message counter (an integer >= 0), got {}", shown(value)));
      continue;
    }
    if (key == "t_client_ms") {
      if (!value.is_number() || !std::isfinite(value.get<double>()))
        fail(spec.type, "t_client_ms", fmt::format("expected the client's send time in milliseconds (a finite number), got {}", shown(value)));
      continue;
    }
    if (key == "ttl_ms") {
      if (!value.is_number() || !(value.get<double>() >= 10 && value.get<double>() <= 1000))
        fail(spec.type, "ttl_ms", fmt::format("expected how long the input stays valid, 10..1000 ms, got {}", shown(value)));
      continue;
    }
    if (key == "type") continue;
    const auto f = std::find_if(spec.fields.begin(), spec.fields.end(), [&](const FieldSpec& x) { return x.name == key; });
    if (f == spec.fields.end()) {
      std::vector<std::string_view> names;
      for (const FieldSpec& x : spec.fields) names.push_back(x.name);
      throw std::invalid_argument(fmt::format("{}: unknown field \"{}\" (expected {})", spec.type, key,
                                              names.empty() ? std::string("no fields besides the envelope's") : join(names, ", ")));
    }
  }
  for (const FieldSpec& f : spec.fields) {
    const auto it = m.find(std::string(f.name));
    if (it == m.end()) {
      if (f.required) throw std::invalid_argument(fmt::format("{}: missing field \"{}\" ({})", spec.type, f.name, to_string(f.kind)));
      continue;
    }
    check_field(spec.type, f, *it, dof);
  }
}

json schema(int dof) {
  json one_of = json::array();
  for (const MessageSpec& m : table()) {
    json props = {{"type", {{"const", std::string(m.type)}}}, {"id", {{"type", json::array({"string", "number"})}}},
                  {"t_s", {{"type", "number"}, {"minimum", 0}}}};
    json required = json::array({"type"});
    for (const FieldSpec& f : m.fields) {
      props[std::string(f.name)] = field_schema(f, dof);
      if (f.required) required.push_back(std::string(f.name));
    }
    json s = {{"title", std::string(m.type)},
              {"description", std::string(m.doc)},
              {"type", "object"},
              {"properties", props},
              {"required", required},
              {"additionalProperties", m.any_fields},
              {"x-telearm-lease", m.needs_lease},
              {"x-telearm-read-only", m.read_only},
              {"x-telearm-runs", to_string(m.runs)}};
    if (m.any_fields) s["properties"]["id"] = json::object();  // any id
    one_of.push_back(std::move(s));
  }
  return {{"$schema", "https://json-schema.org/draft/2020-12/schema"},
          {"title", "telearm station API v1: client messages"},
          {"description", "Generated by `telearm api-schema` from src/telearm/api/messages.cpp; docs/api.md explains each message."},
          {"oneOf", one_of}};
}

std::string typescript() {
  std::string out =
      "// GENERATED by `telearm api-schema --typescript` from src/telearm/api/messages.cpp: do not edit.\n"
      "// tests/unit/api checks that this file is what the registry generates.\n\n";
  std::string names, lease_free, urgent;
  for (const MessageSpec& m : table()) {
    if (m.runs == Runs::script) continue;  // not sent over the WebSocket
    out += fmt::format("/** {} */\nexport interface {}Msg {{\n  type: '{}';\n  id?: number | string;\n", m.doc, pascal(m.type), m.type);
    for (const FieldSpec& f : m.fields) out += fmt::format("  {}{}: {};\n", f.name, f.required ? "" : "?", ts_type(f));
    if (m.any_fields) out += "  [extra: string]: unknown;\n";
    out += "}\n\n";
    names += "  | " + pascal(m.type) + "Msg\n";
    if (!m.needs_lease) lease_free += fmt::format("'{}', ", m.type);
    if (m.runs == Runs::urgent) urgent += fmt::format("'{}', ", m.type);
  }
  out += "/** Every message a client may send to the station. */\nexport type ClientMessage =\n" + names + ";\n\n";
  auto trim = [](std::string s) { return s.size() >= 2 ? s.substr(0, s.size() - 2) : s; };
  out += "/** The messages that need no control lease. */\nexport const LEASE_FREE: readonly string[] = [" + trim(lease_free) + "];\n";
  out += "/** The messages answered where they arrive, ahead of everything (the e-stop). */\nexport const URGENT: readonly string[] = [" + trim(urgent) + "];\n";
  return out;
}

}  // namespace telearm::api
