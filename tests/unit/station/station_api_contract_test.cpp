// The StationApi contract against the real Station (sim backend), for every message in the
// registry (src/telearm/api): a broken variant of each (an unknown field, a missing or mistyped
// field) is refused with `bad_message` naming the field and changes nothing observable; a valid
// one gets a well-formed reply (ok, or a documented error code with a message). The messages are
// built from the registry itself, so a new message is covered the day it is added.
#include "telearm/api/messages.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/station/station.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <set>

namespace telearm::station {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;

// What a message could change, read through the API itself.
json fingerprint(Station& st) {
  const StationSnapshot s = st.snapshot();
  json q = json::array();
  for (int i = 0; i < s.dof; ++i) q.push_back(std::round(s.q_commanded_rad[static_cast<std::size_t>(i)] * 1e4));
  json cal = st.handle({{"type", "calibration_get"}});
  cal.erase("id");
  return {{"state", to_string(s.state)}, {"mode", to_string(s.mode)}, {"q", q}, {"gripper", s.gripper_open},
          {"scene_version", st.scene_version()}, {"scene", st.scene()}, {"playback", to_string(s.playback)},
          {"recording", s.recording}, {"calibration", cal}};
}

// A valid example of a field for the thesis arm (5 joints), inside the arm's ranges.
json example(const api::FieldSpec& f, const json& home_deg) {
  using K = api::FieldKind;
  switch (f.kind) {
    case K::number: return std::clamp(0.5, f.lo, f.hi) == 0.5 ? 0.5 : f.lo;
    case K::integer: return static_cast<std::int64_t>(f.lo);
    case K::string: return "x";
    case K::boolean: return true;
    case K::choice: return std::string(f.choices.front());
    case K::numbers: return f.count == 3 ? json::array({0, 0, 0}) : (f.name == "deg" ? home_deg : json::array({0, 0, 0, 0, 0}));
    case K::object: return json::object();
    case K::array: return json::array({{{"deg", home_deg}}});
  }
  return nullptr;
}

class StationApiContract : public ::testing::Test {
 protected:
  void SetUp() override {
    const RobotModel model = thesis_5dof_model();
    st = std::make_unique<Station>(model, Calibration::thesis_default(model), make_backend("sim", {}));
    st->start(5s);
    ASSERT_TRUE(st->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 3s));
    const json r = st->handle({{"type", "arm"}});
    ASSERT_TRUE(r.value("ok", false)) << r.dump();
    const json w = st->welcome();
    for (const json& j : w["model"]["joints"]) home.push_back(j["home_deg"]);
  }
  std::unique_ptr<Station> st;
  json home = json::array();
};

const std::set<std::string> kCodes = {"bad_message", "no_lease", "bad_state", "device", "not_found", "voided", "busy", "rate_limited"};

void expect_reply_shape(const json& r, const json& sent) {
  EXPECT_EQ(r.value("type", ""), "reply") << r.dump();
  ASSERT_TRUE(r.contains("ok") && r["ok"].is_boolean()) << r.dump();
  if (sent.contains("id")) {
    EXPECT_EQ(r["id"], sent["id"]) << r.dump();
  }
  if (!r["ok"].get<bool>()) {
    EXPECT_TRUE(kCodes.count(r.value("code", ""))) << r.dump();
    EXPECT_FALSE(r.value("error", "").empty()) << r.dump();
  }
}

TEST_F(StationApiContract, EveryBrokenMessageIsRefusedNamingTheFieldAndChangesNothing) {
  for (const api::MessageSpec& spec : api::messages()) {
    if (spec.any_fields || spec.runs == api::Runs::script) continue;
    json valid = {{"type", std::string(spec.type)}, {"id", std::string(spec.type)}};
    for (const api::FieldSpec& f : spec.fields)
      if (f.required) valid[std::string(f.name)] = example(f, home);
    std::vector<std::pair<json, std::string>> broken;
    json extra = valid;
    extra["bogus_field"] = 1;
    broken.emplace_back(extra, "bogus_field");
    for (const api::FieldSpec& f : spec.fields) {
      json wrong = valid;
      wrong[std::string(f.name)] = f.kind == api::FieldKind::string || f.kind == api::FieldKind::choice ? json(false) : json("text");
      broken.emplace_back(wrong, std::string(f.name));
      if (f.required) {
        json missing = valid;
        missing.erase(std::string(f.name));
        broken.emplace_back(missing, std::string(f.name));
      }
    }
    for (const auto& [bad, field] : broken) {
      const json before = fingerprint(*st);
      const json r = st->handle(bad);
      expect_reply_shape(r, bad);
      EXPECT_FALSE(r.value("ok", true)) << bad.dump() << " -> " << r.dump();
      EXPECT_EQ(r.value("code", ""), "bad_message") << bad.dump() << " -> " << r.dump();
      EXPECT_NE(r.value("error", "").find("\"" + field + "\""), std::string::npos) << r.dump();
      EXPECT_EQ(fingerprint(*st), before) << bad.dump() << " changed the station";
    }
  }
}

TEST_F(StationApiContract, EveryValidMessageGetsAWellFormedReply) {
  std::set<std::string> answered;
  for (const api::MessageSpec& spec : api::messages()) {
    if (spec.runs == api::Runs::script) continue;
    json m = {{"type", std::string(spec.type)}, {"id", std::string(spec.type) + "-ok"}};
    for (const api::FieldSpec& f : spec.fields)
      if (f.required) m[std::string(f.name)] = example(f, home);
    if (spec.type == "scene_set") m["scene"] = {{"version", 1}, {"items", json::array()}};
    if (spec.type == "scene_add" || spec.type == "scene_update")
      m["item"] = {{"kind", "keep_out_sphere"}, {"center_mm", {300, 300, 300}}, {"radius_mm", 10}};
    const json r = st->handle(m);
    expect_reply_shape(r, m);
    // A valid message is never a bad message: any refusal is about state (no recording database,
    // no such item, nothing grasped, ...), not about its fields.
    EXPECT_NE(r.value("code", ""), "bad_message") << m.dump() << " -> " << r.dump();
    answered.insert(std::string(spec.type));
    if (spec.type == "estop") {  // leave ESTOP for the messages after it
      ASSERT_TRUE(st->handle({{"type", "reset"}}).value("ok", false));
      ASSERT_TRUE(st->handle({{"type", "arm"}}).value("ok", false));
    }
  }
  EXPECT_GT(answered.size(), 30u);
}

TEST_F(StationApiContract, UnknownAndScriptOnlyTypesAreBadMessages) {
  const json before = fingerprint(*st);
  for (const json& m : {json{{"type", "fly"}}, json{{"type", "wait"}, {"s", 1}}, json{{"type", 3}}, json::array({1})}) {
    const json r = st->handle(m);
    EXPECT_EQ(r.value("code", ""), "bad_message") << m.dump() << " -> " << r.dump();
  }
  EXPECT_EQ(fingerprint(*st), before);
}

}  // namespace
}  // namespace telearm::station
