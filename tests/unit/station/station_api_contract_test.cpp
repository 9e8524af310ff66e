// The StationApi contract, for every message in the registry (src/telearm/api), against every
// implementation: the real Station (sim backend) and the server tests' FakeStationApi
// (tests/support). A broken variant of each message (an unknown field, a missing or mistyped
// field) is refused with `bad_message` naming the field and changes nothing observable; a valid
// one gets a well-formed reply (ok, or a documented error code with a message) — the same reply
// shapes from both. The messages are built from the registry itself, so a new message is
// covered the day it is added.
#include "telearm/api/messages.hpp"
#include "telearm/api/replies.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/station/station.hpp"

#include "fake_station_api.hpp"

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

// A valid example of a field, inside the arm's ranges (home_deg: one angle per joint).
json example(const api::FieldSpec& f, const json& home_deg) {
  using K = api::FieldKind;
  switch (f.kind) {
    case K::number: return std::clamp(0.5, f.lo, f.hi) == 0.5 ? 0.5 : f.lo;
    case K::integer: return static_cast<std::int64_t>(f.lo);
    case K::string: return "x";
    case K::boolean: return true;
    case K::choice: return std::string(f.choices.front());
    case K::numbers: {
      if (f.count == 3) return json::array({0, 0, 0});
      if (f.count == 2) return json::array({0, 1});  // cspace_slice's two joints
      if (f.count == 4) return json::array({1, 0, 0, 0});  // input_sample's unit quaternion
      if (f.name == "deg") return home_deg;
      return json(std::vector<double>(home_deg.size(), 0.0));
    }
    case K::object: return json::object();
    case K::array: return json::array({{{"deg", home_deg}}});
  }
  return nullptr;
}

// One implementation under contract: its API, what a message could change (read through it),
// and the arm's home pose for valid joint targets.
struct Subject {
  virtual ~Subject() = default;
  virtual server::StationApi& api() = 0;
  virtual json fingerprint() = 0;
  virtual json home_deg() = 0;
  virtual void leave_estop() {}
};

struct RealStation : Subject {
  RealStation() {
    const RobotModel model = thesis_5dof_model();
    st = std::make_unique<Station>(model, Calibration::thesis_default(model), make_backend("sim", {}));
    st->start(5s);
    EXPECT_TRUE(st->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 3s));
    const json r = st->handle({{"type", "arm"}});
    EXPECT_TRUE(r.value("ok", false)) << r.dump();
  }
  server::StationApi& api() override { return *st; }
  json fingerprint() override { return telearm::station::fingerprint(*st); }
  json home_deg() override {
    json home = json::array();
    const json w = st->welcome();  // kept: a range-for over a temporary's member would dangle
    for (const json& j : w["model"]["joints"]) home.push_back(j["home_deg"]);
    return home;
  }
  void leave_estop() override {
    ASSERT_TRUE(st->handle({{"type", "reset"}}).value("ok", false));
    ASSERT_TRUE(st->handle({{"type", "arm"}}).value("ok", false));
  }
  std::unique_ptr<Station> st;
};

struct Fake : Subject {
  server::StationApi& api() override { return fake; }
  json fingerprint() override { return {{"handled", fake.handled().size()}, {"scene", fake.scene()}, {"lease_lost", fake.lease_lost_count()}}; }
  json home_deg() override { return json::array({0, 0, 0, 0, 0, 0}); }
  testing::FakeStationApi fake;
};

class StationApiContract : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    if (GetParam() == "station") subject = std::make_unique<RealStation>();
    else subject = std::make_unique<Fake>();
    home = subject->home_deg();
  }
  json handle(const json& m) { return subject->api().handle(m); }
  json fingerprint() { return subject->fingerprint(); }
  std::unique_ptr<Subject> subject;
  json home = json::array();
};

INSTANTIATE_TEST_SUITE_P(Implementations, StationApiContract, ::testing::Values("station", "fake"),
                         [](const ::testing::TestParamInfo<std::string>& p) { return p.param; });

std::set<std::string> codes() {
  std::set<std::string> out;
  for (api::ErrorCode c : api::error_codes()) out.insert(api::to_string(c));
  return out;
}

void expect_reply_shape(const json& r, const json& sent) {
  EXPECT_EQ(r.value("type", ""), "reply") << r.dump();
  ASSERT_TRUE(r.contains("ok") && r["ok"].is_boolean()) << r.dump();
  if (sent.contains("id")) {
    EXPECT_EQ(r["id"], sent["id"]) << r.dump();
  }
  if (!r["ok"].get<bool>()) {
    EXPECT_TRUE(codes().count(r.value("code", ""))) << r.dump();
    EXPECT_FALSE(r.value("error", "").empty()) << r.dump();
  }
}

TEST_P(StationApiContract, EveryBrokenMessageIsRefusedNamingTheFieldAndChangesNothing) {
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
      const json before = fingerprint();
      const json r = handle(bad);
      expect_reply_shape(r, bad);
      EXPECT_FALSE(r.value("ok", true)) << bad.dump() << " -> " << r.dump();
      EXPECT_EQ(r.value("code", ""), "bad_message") << bad.dump() << " -> " << r.dump();
      EXPECT_NE(r.value("error", "").find("\"" + field + "\""), std::string::npos) << r.dump();
      EXPECT_EQ(fingerprint(), before) << bad.dump() << " changed the station";
    }
  }
}

TEST_P(StationApiContract, EveryValidMessageGetsAWellFormedReply) {
  std::set<std::string> answered;
  for (const api::MessageSpec& spec : api::messages()) {
    if (spec.runs == api::Runs::script) continue;
    json m = {{"type", std::string(spec.type)}, {"id", std::string(spec.type) + "-ok"}};
    for (const api::FieldSpec& f : spec.fields)
      if (f.required) m[std::string(f.name)] = example(f, home);
    if (spec.type == "scene_set") m["scene"] = {{"version", 1}, {"items", json::array()}};
    if (spec.type == "plan") m["joints_deg"] = home;  // one goal (both are optional fields)
    if (spec.type == "scene_add" || spec.type == "scene_update")
      m["item"] = {{"kind", "keep_out_sphere"}, {"center_mm", {300, 300, 300}}, {"radius_mm", 10}};
    const json r = handle(m);
    expect_reply_shape(r, m);
    // A valid message is never a bad message: any refusal is about state (no recording database,
    // no such item, nothing grasped, ...), not about its fields.
    EXPECT_NE(r.value("code", ""), "bad_message") << m.dump() << " -> " << r.dump();
    answered.insert(std::string(spec.type));
    if (spec.type == "estop") subject->leave_estop();  // for the messages after it
  }
  EXPECT_GT(answered.size(), 30u);
}

TEST_P(StationApiContract, UnknownAndScriptOnlyTypesAreBadMessages) {
  const json before = fingerprint();
  for (const json& m : {json{{"type", "fly"}}, json{{"type", "wait"}, {"s", 1}}, json{{"type", 3}}, json::array({1})}) {
    const json r = handle(m);
    EXPECT_EQ(r.value("code", ""), "bad_message") << m.dump() << " -> " << r.dump();
  }
  EXPECT_EQ(fingerprint(), before);
}

}  // namespace
}  // namespace telearm::station
