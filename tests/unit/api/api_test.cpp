// The message registry (src/telearm/api) against its other copies: docs/api.md's message table
// (every type, its lease column), the UI's generated web/src/api_types.ts, and its own checker
// — a seeded property test builds a valid message for every spec and then breaks it one way at
// a time (a missing field, an unknown one, a wrong kind, a value out of range), and each broken
// one must be refused naming the field.
#include "telearm/api/messages.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <random>
#include <regex>
#include <set>
#include <sstream>

namespace telearm::api {
namespace {

using nlohmann::json;

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(ApiRegistry, TypesAreUniqueAndFound) {
  std::set<std::string_view> seen;
  for (const MessageSpec& m : messages()) {
    EXPECT_TRUE(seen.insert(m.type).second) << m.type;
    EXPECT_EQ(find(m.type), &m);
    EXPECT_FALSE(m.doc.empty()) << m.type;
  }
  EXPECT_EQ(find("no_such_message"), nullptr);
  ASSERT_NE(find("estop"), nullptr);
  EXPECT_EQ(find("estop")->runs, Runs::urgent);
  EXPECT_FALSE(find("estop")->needs_lease);
}

// docs/api.md's table rows: | `type` [/ `type`] | fields | lease | what |
TEST(ApiRegistry, DocsTableListsExactlyTheRegistrysMessagesWithTheirLease) {
  const std::string doc = slurp(std::string(TELEARM_SOURCE_DIR) + "/docs/api.md");
  const auto begin = doc.find("## Messages to the station");
  ASSERT_NE(begin, std::string::npos);
  const auto end = doc.find("\n## ", begin + 10);
  std::istringstream table(doc.substr(begin, end - begin));
  std::map<std::string, std::string> lease_of;  // type -> the lease column
  const std::regex row(R"(^\|\s*(`[a-z_]+`(?:\s*/\s*`[a-z_]+`)*)\s*\|[^|]*\|\s*([^|]*?)\s*\|)");
  const std::regex name("`([a-z_]+)`");
  std::string line;
  while (std::getline(table, line)) {
    line = std::regex_replace(line, std::regex(R"(\\\|)"), "/");  // an escaped \| inside a cell is not a column
    std::smatch m;
    if (!std::regex_search(line, m, row)) continue;
    const std::string names = m[1], lease = m[2];
    for (auto it = std::sregex_iterator(names.begin(), names.end(), name); it != std::sregex_iterator(); ++it) lease_of[(*it)[1]] = lease;
  }
  std::set<std::string> registry;
  for (const MessageSpec& m : messages()) {
    if (m.runs == Runs::script) {  // documented in the script paragraph instead
      EXPECT_NE(doc.find("\"type\":\"" + std::string(m.type) + "\""), std::string::npos) << m.type << " is not documented";
      continue;
    }
    registry.insert(std::string(m.type));
    const auto it = lease_of.find(std::string(m.type));
    if (it == lease_of.end()) {
      ADD_FAILURE() << "docs/api.md has no row for " << m.type;
      continue;
    }
    if (m.type == "lease") continue;  // its column is "—"
    const bool doc_needs = it->second.rfind("yes", 0) == 0;
    const bool doc_free = it->second.find("no") != std::string::npos && !doc_needs;
    EXPECT_TRUE(doc_needs || doc_free) << m.type << ": lease column \"" << it->second << "\"";
    EXPECT_EQ(doc_needs, m.needs_lease) << m.type << ": docs say \"" << it->second << "\"";
  }
  for (const auto& [type, lease] : lease_of) EXPECT_TRUE(registry.count(type)) << "docs/api.md documents " << type << ", which the registry does not know";
}

TEST(ApiRegistry, TheUisMessageTypesAreWhatTheRegistryGenerates) {
  const std::string committed = slurp(std::string(TELEARM_SOURCE_DIR) + "/web/src/api_types.ts");
  EXPECT_EQ(committed, typescript()) << "web/src/api_types.ts is stale: regenerate it with `telearm api-schema --typescript > web/src/api_types.ts`";
}

TEST(ApiRegistry, SchemaHasOneClosedObjectPerMessage) {
  const json s = schema(5);
  ASSERT_EQ(s["oneOf"].size(), messages().size());
  for (const json& m : s["oneOf"]) {
    const MessageSpec* spec = find(m["title"].get<std::string>());
    ASSERT_NE(spec, nullptr) << m.dump();
    EXPECT_EQ(m["additionalProperties"].get<bool>(), spec->any_fields);
    EXPECT_EQ(m["x-telearm-lease"].get<bool>(), spec->needs_lease);
    for (const FieldSpec& f : spec->fields) EXPECT_TRUE(m["properties"].contains(std::string(f.name))) << spec->type << "." << f.name;
  }
}

// A valid value for a field (seeded), and ways to break it.
json valid_value(const FieldSpec& f, int dof, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  switch (f.kind) {
    case FieldKind::number: return f.lo + u(rng) * (f.hi - f.lo);
    case FieldKind::integer: {
      const double hi = f.hi < 0 ? dof - 1 : std::min(f.hi, 1e6);
      return static_cast<std::int64_t>(f.lo + std::floor(u(rng) * (hi - f.lo + 1) * 0.999));
    }
    case FieldKind::string: return std::string(static_cast<std::size_t>(f.lo), 'x');
    case FieldKind::boolean: return u(rng) < 0.5;
    case FieldKind::choice: return std::string(f.choices[static_cast<std::size_t>(u(rng) * static_cast<double>(f.choices.size())) % f.choices.size()]);
    case FieldKind::numbers: {
      json a = json::array();
      const int n = f.count > 0 ? f.count : dof;
      const double b = f.hi > 0 ? f.hi : 100;
      for (int i = 0; i < n; ++i) a.push_back((2 * u(rng) - 1) * b);
      return a;
    }
    case FieldKind::object: return json::object();
    case FieldKind::array: return json::array({json::object()});
  }
  return nullptr;
}

json valid_message(const MessageSpec& spec, int dof, std::mt19937& rng, bool with_optional) {
  json m = {{"type", std::string(spec.type)}, {"id", 7}};
  for (const FieldSpec& f : spec.fields)
    if (f.required || with_optional) m[std::string(f.name)] = valid_value(f, dof, rng);
  if (spec.type == "input_sample") m["orientation_wxyz"] = json::array({0.5, -0.5, 0.5, -0.5});  // a unit quaternion (decode checks the norm)
  if (spec.type == "input_select" && m.contains("mapping"))  // the mapping's own source: the leader's, or the imu's/phone's
    m["source"] = m["mapping"] == "absolute" || m["mapping"] == "relative" ? "leader" : "imu";
  return m;
}

TEST(ApiRegistry, EveryValidMessagePassesAndEveryBrokenOneIsRefusedNamingItsField) {
  std::mt19937 rng(20261217);
  for (const int dof : {5, 6}) {
    for (const MessageSpec& spec : messages()) {
      for (int trial = 0; trial < 20; ++trial) {
        const json ok = valid_message(spec, dof, rng, trial % 2 == 0);
        EXPECT_NO_THROW(check(spec, ok, dof)) << ok.dump();
      }
      if (spec.any_fields) {
        EXPECT_NO_THROW(check(spec, {{"type", "estop"}, {"id", {{"any", "object"}}}, {"reason", "x"}}, dof));
        continue;
      }
      const json base = valid_message(spec, dof, rng, true);
      auto refused_naming = [&](const json& bad, const std::string& field) {
        try {
          check(spec, bad, dof);
          ADD_FAILURE() << "accepted " << bad.dump();
        } catch (const std::invalid_argument& e) {
          EXPECT_NE(std::string(e.what()).find("\"" + field + "\""), std::string::npos) << e.what();
          EXPECT_EQ(std::string(e.what()).rfind(std::string(spec.type) + ":", 0), 0u) << e.what();
        }
      };
      json extra = base;
      extra["surprise"] = 1;
      refused_naming(extra, "surprise");
      json bad_id = base;
      bad_id["id"] = json::array({1});
      refused_naming(bad_id, "id");
      for (const FieldSpec& f : spec.fields) {
        const std::string n(f.name);
        if (f.required) {
          json missing = base;
          missing.erase(n);
          refused_naming(missing, n);
        }
        json wrong = base;
        wrong[n] = f.kind == FieldKind::string || f.kind == FieldKind::choice ? json(3.5) : json("text");
        refused_naming(wrong, n);
        if (f.kind == FieldKind::number || f.kind == FieldKind::integer) {
          json over = base;
          over[n] = (f.hi < 0 ? dof - 1 : f.hi) + 1;
          refused_naming(over, n);
        }
        if (f.kind == FieldKind::numbers) {
          json short_array = base;
          short_array[n].erase(short_array[n].size() - 1);
          refused_naming(short_array, n);
          json nan = base;
          nan[n][0] = "NaN";
          refused_naming(nan, n);
        }
        if (f.kind == FieldKind::choice) {
          json other = base;
          other[n] = "none_of_them";
          refused_naming(other, n);
        }
      }
    }
  }
}

}  // namespace
}  // namespace telearm::api
