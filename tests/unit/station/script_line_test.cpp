// The `telearm script` line decoder (script_line.hpp), the functions ScriptRunner calls: every
// bad line class is refused with an error that names the class, what was expected and what came,
// and is itself printable (valid UTF-8, checked by nlohmann's strict dump, not by the decoder's
// own validator); good lines decode to what nlohmann alone makes of them.
#include "telearm/station/script_line.hpp"

#include <gtest/gtest.h>

#include <initializer_list>
#include <sstream>
#include <string>

using nlohmann::json;
using namespace telearm::station;

namespace {

// Valid UTF-8 by nlohmann's rules: its strict dump throws type_error 316 otherwise.
bool printable(const std::string& s) {
  try {
    (void)json(s).dump();
    return true;
  } catch (const json::type_error&) {
    return false;
  }
}

struct Refusal {
  ScriptLineProblem problem = ScriptLineProblem::none;
  std::string error;
};

Refusal refused(const std::string& line) {
  Refusal r;
  const std::optional<json> j = decode_script_line(line, r.error, &r.problem);
  EXPECT_FALSE(j.has_value()) << "accepted: " << line.substr(0, 100);
  EXPECT_TRUE(printable(r.error)) << "error is not UTF-8";
  EXPECT_LT(r.error.size(), 600u) << r.error;  // input quoted in excerpts, never whole
  return r;
}

void expect_refused(const std::string& line, ScriptLineProblem p, const std::string& mentions) {
  const Refusal r = refused(line);
  EXPECT_EQ(r.problem, p) << r.error;
  EXPECT_EQ(r.error.rfind(to_string(p), 0), 0u) << "error does not begin with the class: " << r.error;
  EXPECT_NE(r.error.find("expected"), std::string::npos) << r.error;
  EXPECT_NE(r.error.find(mentions), std::string::npos) << "error does not show '" << mentions << "': " << r.error;
}

json accepted(const std::string& line) {
  std::string error = "untouched";
  ScriptLineProblem p = ScriptLineProblem::too_long;
  const std::optional<json> j = decode_script_line(line, error, &p);
  EXPECT_TRUE(j.has_value()) << error;
  EXPECT_EQ(p, ScriptLineProblem::none);
  EXPECT_TRUE(error.empty()) << error;
  return j.value_or(json());
}

// "lit" + std::string(n, c) trips GCC 12's -Wrestrict (a false positive); appends do not.
std::string concat(std::initializer_list<std::string_view> parts) {
  std::string s;
  for (std::string_view p : parts) s.append(p);
  return s;
}

std::string nested(int depth) { return std::string(static_cast<size_t>(depth), '[') + std::string(static_cast<size_t>(depth), ']'); }

}  // namespace

TEST(ScriptLine, ApiMessagesDecodeAsNlohmannParsesThem) {
  for (const char* line : {R"({"type":"arm","id":1})", R"({"type":"joint_target","deg":[20,80,10,90,0],"t_s":0.5})",
                           R"({"type":"wait_until","settled":true,"timeout_s":5})", R"({"type":"wait","s":1.5})",
                           R"({"type":"tool_pose","position_mm":[200,0,150],"zyx_deg":[0,0,0]})",
                           R"({"type":"scene_add","item":{"kind":"keep_out_sphere","center_mm":[200,0,150],"radius_mm":40}})",
                           "  {\"type\" : \"estop\"}\r", R"({"type":"record","action":"start","note":"\u00e9t\u00e9 😀"})"}) {
    EXPECT_EQ(accepted(line), json::parse(line)) << line;
  }
  // Underflow is not overflow: a tiny number is 0 (as for nlohmann), not an error.
  EXPECT_EQ(accepted(R"({"x":1e-999})")["x"].get<double>(), 0.0);
  // A top-level value that is not an object is the station's to refuse (it names the type).
  EXPECT_EQ(accepted("[1,2]"), json::array({1, 2}));
}

TEST(ScriptLine, NotJsonSaysWhatCame) {
  expect_refused("not json", ScriptLineProblem::not_json, "'not json'");
  expect_refused(R"({"type":"arm")", ScriptLineProblem::not_json, R"('{"type":"arm"')");
  expect_refused(R"({"type":"arm"} trailing)", ScriptLineProblem::not_json, "trailing");
  expect_refused("", ScriptLineProblem::not_json, "''");
  // nlohmann alone stops at a NUL byte and would take this line for {"type":"arm"}.
  const std::string nul("{\"type\":\"arm\"}\0{\"type\":\"estop\"", 30);
  ASSERT_TRUE(json::accept(nul.begin(), nul.end()));
  expect_refused(nul, ScriptLineProblem::not_json, "NUL byte at byte 14 of 30");
  expect_refused(std::string("{\"x\":\"a\0b\"}", 11), ScriptLineProblem::not_json, "\\x00");
}

TEST(ScriptLine, NumbersBeyondDoubleRangeAreRefused) {
  expect_refused(R"({"type":"joint_target","deg":[1e999,0,0,0,0]})", ScriptLineProblem::number_out_of_range, "'1e999'");
  expect_refused(R"({"x":-1e400})", ScriptLineProblem::number_out_of_range, "-1e400");
  expect_refused(concat({"[", std::string(400, '9'), "]"}), ScriptLineProblem::number_out_of_range, "1.8e308");
}

TEST(ScriptLine, NanAndInfinityLiteralsAreRefusedByName) {
  expect_refused(R"({"x":NaN})", ScriptLineProblem::non_finite, "'NaN'");
  expect_refused(R"({"x":[1,-Infinity]})", ScriptLineProblem::non_finite, "'-Infinity'");
  expect_refused(R"({"x":Infinity})", ScriptLineProblem::non_finite, "'Infinity'");
  expect_refused(R"({"x":inf})", ScriptLineProblem::non_finite, "'inf'");
  expect_refused(R"({"x":nan})", ScriptLineProblem::non_finite, "no NaN");
  // The words inside strings are text, and other bare words are simply not JSON.
  EXPECT_EQ(accepted(R"({"note":"NaN Infinity \" inf"})")["note"], "NaN Infinity \" inf");
  expect_refused(R"({"x":nope})", ScriptLineProblem::not_json, "nope");
}

TEST(ScriptLine, InvalidUtf8IsRefusedAndQuotedAsEscapes) {
  expect_refused("{\"x\":\"\xff\xfe\"}", ScriptLineProblem::not_utf8, "byte 0xff at byte 6");
  expect_refused("{\"x\":\"\xff\xfe\"}", ScriptLineProblem::not_utf8, "\\xff\\xfe");
  expect_refused("{\"x\":\"\xc0\xaf\"}", ScriptLineProblem::not_utf8, "0xc0");          // overlong '/'
  expect_refused("{\"x\":\"\xed\xa0\x80\"}", ScriptLineProblem::not_utf8, "0xed");      // a surrogate
  expect_refused("{\"x\":\"\xf4\x90\x80\x80\"}", ScriptLineProblem::not_utf8, "0xf4");  // above U+10FFFF
  expect_refused("{\"x\":\"\xe2\x82", ScriptLineProblem::not_utf8, "0xe2");            // cut at the end
  expect_refused("\x80{}", ScriptLineProblem::not_utf8, "at byte 0");                   // outside a string
  // Far into a long line: the excerpt shows the place, not the start.
  expect_refused(concat({"{\"x\":\"", std::string(500, 'a'), "\xff\"}"}), ScriptLineProblem::not_utf8, "...aaaa");
}

TEST(ScriptLine, NestingBeyondTheLimitIsRefusedBeforeParsing) {
  EXPECT_EQ(accepted(nested(kMaxScriptDepth)), json::parse(nested(kMaxScriptDepth)));
  expect_refused(nested(kMaxScriptDepth + 1), ScriptLineProblem::too_deep, "at most 64 levels");
  expect_refused(concat({R"({"type":"arm","x":)", nested(100000), "}"}), ScriptLineProblem::too_deep, "level 65");
  // Unbalanced deep openers (the parser would never see the end) are refused just the same.
  expect_refused(std::string(100000, '{'), ScriptLineProblem::too_deep, "(100000 bytes)");
  // Brackets inside strings (also after an escaped quote) are not nesting.
  const std::string in_string = concat({R"({"note":"\")", std::string(1000, '['), R"("})"});
  EXPECT_EQ(accepted(in_string), json::parse(in_string));
}

TEST(ScriptLine, LinesOverTheSizeLimitAreRefused) {
  // Exactly the limit: a valid JSON string of kMaxScriptLineBytes bytes.
  const std::string at_limit = concat({"\"", std::string(kMaxScriptLineBytes - 2, 'a'), "\""});
  ASSERT_EQ(at_limit.size(), kMaxScriptLineBytes);
  EXPECT_TRUE(accepted(at_limit).is_string());
  expect_refused(at_limit + " ", ScriptLineProblem::too_long, "got 1048577 bytes");
  const ScriptLineCheck c = script_line_too_long(2u << 20, concat({"{\"x\":\"", std::string(200, 'b')}));
  EXPECT_EQ(c.problem, ScriptLineProblem::too_long);
  EXPECT_NE(c.error.find("at most 1048576 bytes per line, got 2097152 bytes"), std::string::npos) << c.error;
  EXPECT_LT(c.error.size(), 200u) << c.error;
}

TEST(ScriptLine, ExcerptsCutOnCharacterBoundaries) {
  // "é" is 2 bytes, "€" 3, "😀" 4: at every cut the excerpt is printable and no longer than asked.
  const std::string mixed = "aé€😀b😀€éa";
  for (size_t max = 0; max <= mixed.size() + 1; ++max) {
    const std::string e = script_excerpt(mixed, max);
    EXPECT_TRUE(printable(e)) << "max " << max;
    const size_t kept = e.find("...") == std::string::npos ? e.size() : e.find("...");
    EXPECT_LE(kept, max);
    EXPECT_EQ(e.find("...") == std::string::npos, max >= mixed.size()) << e;
  }
  const std::string long_e = script_excerpt(concat({std::string(300, 'x'), std::string(100, '\xc3')}));
  EXPECT_EQ(long_e, std::string(80, 'x') + "... (400 bytes)");
  EXPECT_EQ(script_excerpt("a\tb\x01\xff"), "a\\x09b\\x01\\xff");
  // The limit is on what is written: escapes count 4 bytes each.
  std::string escaped;
  for (int i = 0; i < 20; ++i) escaped += "\\xff";
  EXPECT_EQ(script_excerpt(std::string(200, '\xff')), escaped + "... (200 bytes)");
  // A long multi-byte string in a line that is not JSON: the quoted part stays whole characters.
  std::string e_acute;
  for (int i = 0; i < 300; ++i) e_acute += "é";
  const Refusal r = refused("{\"type\":\"arm\",\"note\":\"" + e_acute);  // unterminated
  EXPECT_EQ(r.problem, ScriptLineProblem::not_json) << r.error;
  EXPECT_NE(r.error.find("(622 bytes)"), std::string::npos) << r.error;
}

TEST(ScriptLine, TimeStampIsBoundedAndNamed) {
  std::string error;
  EXPECT_EQ(script_time_s(json(0), error), 0.0);
  EXPECT_EQ(script_time_s(json(2.5), error), 2.5);
  EXPECT_EQ(script_time_s(json(kMaxScriptTimeS), error), kMaxScriptTimeS);
  for (const json& bad : {json(1e10), json(9.3e9), json(-0.5), json(kMaxScriptTimeS + 1), json("5"), json(true), json(nullptr)}) {
    error.clear();
    EXPECT_FALSE(script_time_s(bad, error).has_value()) << bad.dump();
    EXPECT_EQ(error.rfind("\"t_s\": expected", 0), 0u) << error;
    EXPECT_NE(error.find("[0, 1e6]"), std::string::npos) << error;
  }
  error.clear();
  (void)script_time_s(json(1e10), error);
  EXPECT_NE(error.find("got 10000000000"), std::string::npos) << error;
  error.clear();
  (void)script_time_s(json("5"), error);
  EXPECT_NE(error.find("got string \"5\""), std::string::npos) << error;
}

TEST(ScriptLine, ReaderDropsOverlongLinesAndKeepsTheRest) {
  const std::string big(2u << 20, 'z');
  std::istringstream in(concat({"first\n", big, "\n\nexactly10b\n", "eleven_byte\r\nlast"}));
  ScriptLineRead r;
  ASSERT_TRUE(read_script_line(in, r, 10));
  EXPECT_EQ(r.text, "first");
  EXPECT_FALSE(r.too_long);
  ASSERT_TRUE(read_script_line(in, r, 10));
  EXPECT_TRUE(r.too_long);
  EXPECT_EQ(r.bytes, big.size());
  EXPECT_LE(r.text.size(), 2 * kScriptExcerptBytes);  // only the head is kept
  EXPECT_EQ(r.text, big.substr(0, r.text.size()));
  ASSERT_TRUE(read_script_line(in, r, 10));
  EXPECT_EQ(r.text, "");
  ASSERT_TRUE(read_script_line(in, r, 10));
  EXPECT_EQ(r.text, "exactly10b");
  EXPECT_FALSE(r.too_long);
  ASSERT_TRUE(read_script_line(in, r, 10));
  EXPECT_TRUE(r.too_long);  // the '\r' counts: the decoder, not the reader, treats it as space
  EXPECT_EQ(r.bytes, 12u);
  ASSERT_TRUE(read_script_line(in, r, 10));  // no newline at the end: still a line
  EXPECT_EQ(r.text, "last");
  EXPECT_FALSE(read_script_line(in, r, 10));
  EXPECT_TRUE(in.eof());
  EXPECT_FALSE(in.bad());
}
