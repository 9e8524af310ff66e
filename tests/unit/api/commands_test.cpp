// The typed commands (src/telearm/api/commands.hpp) against the registry they are decoded by:
// the variant lists the registry's messages in its order; every valid message decodes, and the
// command encodes back to the message it came from (so every field the spec lists is read into
// the struct and none is dropped); every message the registry refuses, decode refuses, with the
// message's id kept for the reply; the enums' names are the registry's choices; the replies and
// pushed messages are encoded as docs/api.md shows them.
#include "telearm/api/commands.hpp"
#include "telearm/api/replies.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>
#include <set>
#include <sstream>

namespace telearm::api {
namespace {

using nlohmann::json;

TEST(ApiCommands, TheVariantListsTheRegistrysMessagesInItsOrder) {
  const std::vector<std::string_view> types = command_types();
  ASSERT_EQ(types.size(), messages().size());
  for (std::size_t i = 0; i < types.size(); ++i) EXPECT_EQ(types[i], messages()[i].type) << i;
}

// A valid message for `spec` (seeded): every field, or only the required ones.
json valid(const MessageSpec& spec, int dof, std::mt19937& rng, bool all) {
  std::uniform_real_distribution<double> u(0, 1);
  json m = {{"type", std::string(spec.type)}};
  for (const FieldSpec& f : spec.fields) {
    if (!f.required && !all) continue;
    const std::string n(f.name);
    switch (f.kind) {
      case FieldKind::number: m[n] = f.lo + u(rng) * (f.hi - f.lo); break;
      case FieldKind::integer: {
        const double hi = f.hi < 0 ? dof - 1 : std::min(f.hi, 1e6);
        m[n] = static_cast<std::int64_t>(f.lo + std::floor(u(rng) * (hi - f.lo + 1) * 0.999));
        break;
      }
      case FieldKind::string: m[n] = std::string(static_cast<std::size_t>(f.lo) + 3, 'a'); break;
      case FieldKind::boolean: m[n] = true; break;  // wait_until's settled: only true is meaningful
      case FieldKind::choice: m[n] = std::string(f.choices[static_cast<std::size_t>(u(rng) * 1000) % f.choices.size()]); break;
      case FieldKind::numbers: {
        json a = json::array();
        const int count = f.count > 0 ? f.count : dof;
        for (int i = 0; i < count; ++i) a.push_back((2 * u(rng) - 1) * (f.hi > 0 ? f.hi : 100));
        m[n] = a;
        break;
      }
      case FieldKind::object: m[n] = {{"kind", "object"}, {"r", u(rng)}}; break;
      case FieldKind::array: m[n] = json::array({{{"deg", json::array({u(rng)})}}}); break;
    }
  }
  // wait_until needs one of its conditions; plan exactly one goal; cspace_slice two joints.
  if (spec.type == WaitUntil::kType && !m.contains("state") && !m.contains("settled")) m["settled"] = true;
  if (spec.type == PlanPath::kType) {
    if (m.contains("joints_deg")) {
      m.erase("position_mm");
      m.erase("zyx_deg");
    } else {
      m["joints_deg"] = json(std::vector<double>(static_cast<std::size_t>(dof), 0.0));
    }
  }
  if (spec.type == CspaceSlice::kType) m["joints"] = json::array({static_cast<int>(u(rng) * 100) % (dof - 1), dof - 1});
  if (spec.type == InputSample::kType) {  // a unit quaternion (decode checks the norm)
    const double w = 2 * u(rng) - 1, x = 2 * u(rng) - 1, y = 2 * u(rng) - 1, z = 2 * u(rng) - 1, n = std::sqrt(w * w + x * x + y * y + z * z);
    m["orientation_wxyz"] = json::array({w / n, x / n, y / n, z / n});
  }
  if (spec.type == InputSelect::kType && m.contains("mapping"))  // the mapping's own source: the leader's, or the imu's/phone's
    m["source"] = m["mapping"] == "absolute" || m["mapping"] == "relative" ? "leader" : (u(rng) < 0.5 ? "imu" : "phone");
  return m;
}

TEST(ApiCommands, EveryValidMessageDecodesAndEncodesBackToItself) {
  std::mt19937 rng(20261217);
  for (const int dof : {5, 6}) {
    for (const MessageSpec& spec : messages()) {
      for (int trial = 0; trial < 20; ++trial) {
        json m = valid(spec, dof, rng, /*all=*/true);
        std::string text_id = "k";
        text_id += std::to_string(trial);
        m["id"] = trial % 2 ? json(trial) : json(text_id);
        const Message d = decode(m, dof);
        EXPECT_EQ(d.spec, &spec);
        EXPECT_EQ(&spec_of(d.command), &spec);
        EXPECT_EQ(d.id, m["id"]);
        EXPECT_EQ(d.raw, m);
        json back = encode(d.command);
        back["id"] = m["id"];
        // All fields given: the command holds every one of them and nothing else.
        EXPECT_EQ(back, m) << spec.type;
        // Only the required ones: the defaults fill the rest, and that is stable.
        const json few = valid(spec, dof, rng, /*all=*/false);
        const json once = encode(decode(few, dof).command);
        EXPECT_EQ(encode(decode(once, dof).command), once) << few.dump();
        for (const auto& [k, v] : few.items()) EXPECT_EQ(once.at(k), v) << spec.type << " " << k;
      }
    }
  }
}

TEST(ApiCommands, WhatTheRegistryRefusesDecodeRefusesKeepingTheId) {
  std::mt19937 rng(7);
  for (const MessageSpec& spec : messages()) {
    if (spec.any_fields) continue;
    json m = valid(spec, 6, rng, true);
    m["id"] = 41;
    m["surprise"] = true;
    try {
      (void)decode(m, 6);
      ADD_FAILURE() << "decoded " << m.dump();
    } catch (const DecodeError& e) {
      EXPECT_EQ(e.id(), 41);
      EXPECT_NE(std::string(e.what()).find("\"surprise\""), std::string::npos) << e.what();
    }
  }
  auto refused = [](const json& m, const std::string& says, const json& id) {
    try {
      (void)decode(m, 5);
      ADD_FAILURE() << "decoded " << m.dump();
    } catch (const DecodeError& e) {
      EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << e.what();
      EXPECT_EQ(e.id(), id) << m.dump();
    }
  };
  refused(json::array({1}), "expected a JSON object", nullptr);
  refused({{"id", 3}}, "expected a string field \"type\"", 3);
  refused({{"type", 4}, {"id", "a"}}, "expected a string field \"type\"", "a");
  refused({{"type", "fly"}, {"id", 5}}, "unknown message type string \"fly\"", 5);
  refused({{"type", "joint_target"}, {"deg", {1, 2, 3, 4}}, {"id", 6}}, "\"deg\"", 6);
  refused({{"type", "mode"}, {"mode", "direct"}, {"id", {{"x", 1}}}}, "\"id\"", nullptr);  // an object id is no id
  refused({{"type", "wait_until"}, {"settled", false}}, "expected true", nullptr);
  refused({{"type", "wait_until"}, {"timeout_s", 1}}, "got neither", nullptr);
  // plan: exactly one goal, a pose goal whole; cspace_slice: two different whole joint indices.
  const json zeros = json::array({0, 0, 0, 0, 0});
  refused({{"type", "plan"}, {"id", 7}}, "got neither", 7);
  refused({{"type", "plan"}, {"joints_deg", zeros}, {"position_mm", {1, 2, 3}}, {"zyx_deg", {0, 0, 0}}}, "got both", nullptr);
  refused({{"type", "plan"}, {"position_mm", {1, 2, 3}}}, "got only \"position_mm\"", nullptr);
  refused({{"type", "plan"}, {"zyx_deg", {0, 0, 0}}}, "got only \"zyx_deg\"", nullptr);
  refused({{"type", "plan"}, {"joints_deg", zeros}, {"algorithm", "astar"}}, "\"algorithm\"", nullptr);
  refused({{"type", "plan"}, {"joints_deg", zeros}, {"time_budget_s", 0}}, "\"time_budget_s\"", nullptr);
  refused({{"type", "plan"}, {"joints_deg", zeros}, {"seed", -1}}, "\"seed\"", nullptr);
  refused({{"type", "cspace_slice"}, {"joints", {0.5, 1}}}, "\"joints\"[0]: expected a joint index", nullptr);
  refused({{"type", "cspace_slice"}, {"joints", {-1, 1}}}, "\"joints\"[0]", nullptr);
  refused({{"type", "cspace_slice"}, {"joints", {2, 2}}}, "two different joints", nullptr);
  refused({{"type", "cspace_slice"}, {"joints", {0, 1}}, {"cells", 4}}, "\"cells\"", nullptr);
  refused({{"type", "cspace_slice"}, {"joints", {0, 1}}, {"fixed_deg", {1, 2}}}, "\"fixed_deg\"", nullptr);
  refused({{"type", "ik_branches"}, {"position_mm", {1, 2, 3}}}, "\"zyx_deg\"", nullptr);
}

TEST(ApiCommands, TheEstopDecodesWhateverElseItHolds) {
  for (const json& id : {json(nullptr), json(1), json("a"), json({{"any", "object"}}), json::array({1, 2})}) {
    json m = {{"type", "estop"}, {"reason", "operator"}, {"deg", "nonsense"}};
    if (!id.is_null()) m["id"] = id;
    const Message d = decode(m, 6);
    EXPECT_TRUE(d.is<Estop>());
    EXPECT_EQ(d.id, id);
  }
}

TEST(ApiCommands, EnumNamesAreTheRegistrysChoicesInOrder) {
  const FieldSpec& modes = find("mode")->fields.at(0);
  for (std::size_t i = 0; i < modes.choices.size(); ++i) EXPECT_EQ(to_string(static_cast<ModeName>(i)), modes.choices[i]);
  const FieldSpec& states = find("wait_until")->fields.at(0);
  ASSERT_EQ(states.name, "state");
  for (std::size_t i = 0; i < states.choices.size(); ++i) EXPECT_EQ(to_string(static_cast<StateName>(i)), states.choices[i]);
}

// The input messages' checks the registry's field kinds cannot say (docs/api.md, docs/input.md):
// a quaternion that is not a unit one, a mapping for a source that has none.
TEST(ApiCommands, InputMessagesRefuseWhatTheFieldKindsCannotSay) {
  auto refused = [](const json& m, const std::string& says) {
    try {
      (void)decode(m, 5);
      ADD_FAILURE() << "decoded " << m.dump();
    } catch (const DecodeError& e) {
      EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << e.what();
    }
  };
  refused({{"type", "input_sample"}, {"source", "phone"}, {"orientation_wxyz", {0.5, 0, 0, 0}}, {"deadman", true}},
          "input_sample: \"orientation_wxyz\": expected a unit quaternion (norm 1 ± 0.05), got norm 0.500");
  refused({{"type", "input_sample"}, {"source", "phone"}, {"orientation_wxyz", {0, 0, 0, 0}}, {"deadman", true}}, "got norm 0.000");
  refused({{"type", "input_sample"}, {"source", "leader"}, {"orientation_wxyz", {1, 0, 0, 0}}, {"deadman", true}}, "\"source\"");
  refused({{"type", "input_select"}, {"source", "imu"}, {"mapping", "relative"}}, "input_select: \"mapping\": the imu's are orientation or tilt, got \"relative\"");
  refused({{"type", "input_select"}, {"source", "imu"}, {"mapping", "absolute"}}, "the imu's are orientation or tilt, got \"absolute\"");
  refused({{"type", "input_select"}, {"source", "phone"}, {"mapping", "absolute"}}, "the phone's are orientation or tilt, got \"absolute\"");
  refused({{"type", "input_select"}, {"source", "leader"}, {"mapping", "tilt"}}, "input_select: \"mapping\": the leader's are absolute or relative, got \"tilt\"");
  refused({{"type", "input_select"}, {"source", "leader"}, {"mapping", "orientation"}}, "the leader's are absolute or relative, got \"orientation\"");
  refused({{"type", "input_select"}, {"source", "browser"}, {"mapping", "tilt"}}, "the browser has none, got \"tilt\"");
  refused({{"type", "input_select"}, {"source", "imu"}, {"mapping", "tilted"}}, "\"mapping\"");
  // The new values decode for their sources and encode back.
  for (const char* src : {"imu", "phone"})
    for (const char* mapping : {"orientation", "tilt"}) {
      const json in = {{"type", "input_select"}, {"source", src}, {"mapping", mapping}};
      const Message d = decode(in, 5);
      EXPECT_EQ(std::get<InputSelect>(d.command).mapping, std::string(mapping) == "tilt" ? InputMapping::tilt : InputMapping::orientation);
      EXPECT_EQ(encode(d.command).value("mapping", ""), mapping) << src;
    }
  refused({{"type", "input_scale"}, {"source", "leader"}, {"scale", 5}}, "\"scale\"");
  refused({{"type", "clutch"}, {"engaged", "yes"}}, "\"engaged\"");
  // Within the tolerance, the quaternion is kept as sent (the hub normalises it).
  const Message m = decode({{"type", "input_sample"}, {"source", "phone"}, {"orientation_wxyz", {1.03, 0, 0, 0}}, {"deadman", false}}, 5);
  EXPECT_DOUBLE_EQ(std::get<InputSample>(m.command).orientation_wxyz[0], 1.03);
}

TEST(ApiCommands, OperatorEventsAreWhatTheOperatorDidNotTheMotionInputs) {
  std::set<std::string_view> events;
  std::mt19937 rng(3);
  for (const MessageSpec& spec : messages())
    if (is_operator_event(decode(valid(spec, 6, rng, true), 6).command)) events.insert(spec.type);
  const std::set<std::string_view> expected = {"reset", "arm", "disarm", "mode", "stop", "scene_set", "scene_add", "input_select", "clutch", "input_scale",
                                               "scene_update", "scene_remove", "play", "grasp", "release", "replay", "execute"};
  EXPECT_EQ(events, expected);
}

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(ApiReplies, EncodedAsDocsApiShowsThem) {
  EXPECT_EQ(encode(Reply::success(7)), json::parse(R"({"type":"reply","id":7,"ok":true})"));
  EXPECT_EQ(encode(Reply::failure(8, ErrorCode::bad_message, "x")), json::parse(R"({"type":"reply","id":8,"ok":false,"code":"bad_message","error":"x"})"));
  EXPECT_EQ(encode(Reply::success(nullptr, {{"item_id", "o1"}, {"id", "ignored"}})), json::parse(R"({"type":"reply","ok":true,"item_id":"o1"})"));
  EXPECT_EQ(encode(EstopConfirmed{json({{"a", 1}}), true, ""}), json::parse(R"({"type":"estop_confirmed","id":{"a":1},"ok":true})"));
  EXPECT_EQ(encode(EstopConfirmed{nullptr, false, "no answer"}), json::parse(R"({"type":"estop_confirmed","ok":false,"error":"no answer"})"));
  EXPECT_EQ(encode(LeaseChanged{3}), json::parse(R"({"type":"lease","holder":3})"));
  EXPECT_EQ(encode(LeaseChanged{0}), json::parse(R"({"type":"lease","holder":null})"));
  EXPECT_EQ(encode(ScenePush{{{"version", 1}}}), json::parse(R"({"type":"scene","scene":{"version":1}})"));
  Welcome w;
  w.client = 4;
  w.id = "h";
  const json j = encode(w);
  EXPECT_EQ(j["type"], "welcome");
  EXPECT_EQ(j["client"], 4);
  EXPECT_EQ(j["id"], "h");
  EXPECT_EQ(addressed(j, 9, nullptr).count("id"), 0u);
  EXPECT_EQ(addressed(j, 9, nullptr)["client"], 9);
}

TEST(ApiReplies, EveryErrorCodeIsDocumentedAndNoOtherIs) {
  const std::string doc = slurp(std::string(TELEARM_SOURCE_DIR) + "/docs/api.md");
  const auto at = doc.find("Error codes:");
  ASSERT_NE(at, std::string::npos);
  const std::string para = doc.substr(at, doc.find("\n\n", at) - at);
  // The codes are the backticked words outside parentheses (inside: examples, not codes).
  std::set<std::string> documented;
  int depth = 0;
  for (std::size_t p = 0; p < para.size(); ++p) {
    if (para[p] == '(') ++depth;
    if (para[p] == ')') --depth;
    if (para[p] != '`') continue;
    const std::size_t q = para.find('`', p + 1);
    if (depth == 0) documented.insert(para.substr(p + 1, q - p - 1));
    p = q;
  }
  std::set<std::string> ours;
  for (ErrorCode c : error_codes()) ours.insert(to_string(c));
  EXPECT_EQ(ours, documented);
}

}  // namespace
}  // namespace telearm::api
