// The batch fast-path scanner against nlohmann::json: whenever it accepts a line, it must read
// exactly what nlohmann reads; lines outside its subset must be declined, never misread.
#include "json_line_scanner.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <random>
#include <string>

namespace telearm::cli {
namespace {

using nlohmann::json;

void expect_same_as_nlohmann(const std::string& line) {
  ScannedLine s;
  if (!scan_json_line(line, s)) return;  // declined: the full parser takes it
  json j;
  ASSERT_NO_THROW(j = json::parse(line)) << "scanner accepted invalid JSON: " << line;
  ASSERT_TRUE(j.is_object()) << line;
  ASSERT_EQ(j.size(), s.count) << line;
  for (size_t f = 0; f < s.count; ++f) {
    const json& v = j.at(std::string(s.fields[f].key));
    if (s.fields[f].is_bool) {
      ASSERT_EQ(v.get<bool>(), s.fields[f].bool_value) << line;
      continue;
    }
    ASSERT_EQ(v.size(), s.fields[f].count) << line;
    for (size_t i = 0; i < v.size(); ++i) ASSERT_EQ(v[i].get<double>(), s.fields[f].numbers[i]) << line;
  }
}

TEST(JsonLineScanner, AcceptsTheBatchShapes) {
  ScannedLine s;
  ASSERT_TRUE(scan_json_line(R"( {"pose": [1, -2.5, 3e2, 0, -0.0, 1E-3], "seed_deg":[0,0,0,0,0,0], "all": true} )", s));
  ASSERT_EQ(s.count, 3u);
  EXPECT_EQ(s.fields[0].key, "pose");
  EXPECT_EQ(s.fields[0].numbers[2], 300.0);
  EXPECT_TRUE(s.fields[2].is_bool && s.fields[2].bool_value);
}

TEST(JsonLineScanner, DeclinesWhatItDoesNotFullyUnderstand) {
  ScannedLine s;
  for (const char* bad : {"{}", "[1,2]", "{\"a\":[01]}", "{\"a\":[1.]}", "{\"a\":[.5]}", "{\"a\":[nan]}", "{\"a\":[inf]}",
                          "{\"a\":[1e999]}", "{\"a\":\"x\"}", "{\"a\":[1]} x", "{\"a\":[1],}", "{\"a\\u0041\":[1]}",
                          "{\"a\":[1],\"a\":[2]}", "{\"a\":[[1]]}", "{\"a\":null}", "{\"a\":[1 2]}", "{\"a\":[+1]}", "{\"a\":tru}"})
    EXPECT_FALSE(scan_json_line(bad, s)) << bad;
}

TEST(JsonLineScanner, AgreesWithNlohmannOnRandomMutations) {
  std::mt19937_64 rng(21);
  const std::string base = R"({"pose":[150.25,-120,80e-1,20,-30.5,40],"seed_deg":[0,1,2,3,4,5],"all":false})";
  const std::string alphabet = "{}[]\":,.-+eE0123456789 tfalsrunx\\";
  for (int k = 0; k < 200000; ++k) {
    std::string line = base;
    const int edits = 1 + static_cast<int>(rng() % 3);
    for (int e = 0; e < edits; ++e) {
      const size_t pos = rng() % line.size();
      switch (rng() % 3) {
        case 0: line[pos] = alphabet[rng() % alphabet.size()]; break;
        case 1: line.erase(pos, 1); break;
        default: line.insert(pos, 1, alphabet[rng() % alphabet.size()]);
      }
    }
    expect_same_as_nlohmann(line);
    if (::testing::Test::HasFatalFailure()) return;
  }
}

}  // namespace
}  // namespace telearm::cli
