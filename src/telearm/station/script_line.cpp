#include "telearm/station/script_line.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <istream>

namespace telearm::station {

using nlohmann::json;

namespace {

unsigned byte_at(std::string_view s, std::size_t i) { return static_cast<unsigned char>(s[i]); }

// Length of the well-formed UTF-8 sequence at s[i] (RFC 3629: no overlong forms, no surrogates,
// nothing above U+10FFFF; the same rules nlohmann applies inside strings), 0 when there is none.
std::size_t utf8_sequence(std::string_view s, std::size_t i) {
  const unsigned b0 = byte_at(s, i);
  if (b0 < 0x80) return 1;
  std::size_t n = 0;
  std::uint32_t cp = 0;
  if (b0 >= 0xC2 && b0 <= 0xDF) {
    n = 2;
    cp = b0 & 0x1F;
  } else if (b0 >= 0xE0 && b0 <= 0xEF) {
    n = 3;
    cp = b0 & 0x0F;
  } else if (b0 >= 0xF0 && b0 <= 0xF4) {
    n = 4;
    cp = b0 & 0x07;
  } else {
    return 0;
  }
  if (i + n > s.size()) return 0;
  for (std::size_t k = 1; k < n; ++k) {
    const unsigned b = byte_at(s, i + k);
    if ((b & 0xC0) != 0x80) return 0;
    cp = (cp << 6) | (b & 0x3F);
  }
  if (n == 3 && (cp < 0x800 || (cp >= 0xD800 && cp <= 0xDFFF))) return 0;
  if (n == 4 && (cp < 0x10000 || cp > 0x10FFFF)) return 0;
  return n;
}

// script_excerpt, with the size after a cut given as `total_bytes`.
std::string excerpt_of(std::string_view text, std::size_t max_bytes, std::size_t total_bytes) {
  std::string out;
  std::size_t i = 0;
  while (i < text.size()) {
    const std::size_t n = utf8_sequence(text, i);
    const unsigned b = byte_at(text, i);
    const bool escape = n == 0 || (n == 1 && (b < 0x20 || b == 0x7F));
    // The limit is on what is written (an escape is 4 bytes), and never half a character.
    if (out.size() + (escape ? 4 : n) > max_bytes) break;
    if (escape)
      out += fmt::format("\\x{:02x}", b);
    else
      out.append(text.substr(i, n));
    i += escape ? 1 : n;
  }
  if (i < text.size()) out += fmt::format("... ({} bytes)", total_bytes);
  return out;
}

// The excerpt around byte `at`: from a little before it (on a character boundary), so an error
// deep inside a long line still shows the place.
std::string excerpt_near(std::string_view line, std::size_t at) {
  std::size_t start = at > 20 ? at - 20 : 0;
  // Back to a lead byte (the bytes before `at` are well-formed, so at most three steps).
  while (start > 0 && (byte_at(line, start) & 0xC0) == 0x80) --start;
  return (start > 0 ? "..." : "") + excerpt_of(line.substr(start), kScriptExcerptBytes, line.size());
}

bool token_char(char c) {
  return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '.' || c == '+' || c == '-' || c == '_';
}

// NaN, Infinity, inf (any case, optionally signed): what other encoders write for non-finite
// numbers, which JSON does not have.
bool non_finite_literal(std::string_view token) {
  if (!token.empty() && (token[0] == '-' || token[0] == '+')) token.remove_prefix(1);
  std::string lower(token);
  std::transform(lower.begin(), lower.end(), lower.begin(), [](char c) { return static_cast<char>(c >= 'A' && c <= 'Z' ? c - 'A' + 'a' : c); });
  return lower == "nan" || lower == "inf" || lower == "infinity";
}

// nlohmann's what() without its "[json.exception.parse_error.101] " prefix, cut to size (it quotes
// the last token read, which can be a whole long string).
std::string parser_detail(const json::exception& e) {
  std::string_view w = e.what();
  if (!w.empty() && w[0] == '[') {
    const std::size_t close = w.find("] ");
    if (close != std::string_view::npos) w.remove_prefix(close + 2);
  }
  return script_excerpt(w, 2 * kScriptExcerptBytes);
}

ScriptLineCheck refuse(ScriptLineProblem p, std::string what) {
  return {p, fmt::format("{}: {}", to_string(p), what)};
}

}  // namespace

const char* to_string(ScriptLineProblem p) {
  switch (p) {
    case ScriptLineProblem::none: return "";
    case ScriptLineProblem::too_long: return "line too long";
    case ScriptLineProblem::not_utf8: return "not UTF-8";
    case ScriptLineProblem::too_deep: return "nested too deep";
    case ScriptLineProblem::non_finite: return "not a JSON number";
    case ScriptLineProblem::not_json: return "not JSON";
    case ScriptLineProblem::number_out_of_range: return "number out of range";
  }
  return "?";
}

std::string script_excerpt(std::string_view text, std::size_t max_bytes) { return excerpt_of(text, max_bytes, text.size()); }

ScriptLineCheck script_line_too_long(std::size_t bytes, std::string_view head) {
  return refuse(ScriptLineProblem::too_long,
                fmt::format("expected at most {} bytes per line, got {} bytes, beginning '{}'", kMaxScriptLineBytes, bytes,
                            script_excerpt(head.substr(0, std::min(head.size(), kScriptExcerptBytes)))));
}

ScriptLineCheck check_script_line(std::string_view line) {
  if (line.size() > kMaxScriptLineBytes) return script_line_too_long(line.size(), line);
  for (std::size_t i = 0; i < line.size();) {
    const std::size_t n = utf8_sequence(line, i);
    if (n == 0)
      return refuse(ScriptLineProblem::not_utf8, fmt::format("expected UTF-8 text, got byte 0x{:02x} at byte {} of {}: '{}'", byte_at(line, i), i,
                                                             line.size(), excerpt_near(line, i)));
    i += n;
  }
  // nlohmann takes a NUL byte for the end of the input and would ignore what follows it; in a
  // string a raw NUL is not JSON either.
  if (const std::size_t nul = line.find('\0'); nul != std::string_view::npos)
    return refuse(ScriptLineProblem::not_json, fmt::format("expected JSON text (no NUL bytes), got a NUL byte at byte {} of {}: '{}'", nul,
                                                           line.size(), excerpt_near(line, nul)));
  // Depth and literals outside strings, in one pass over the text (the parser never sees a line
  // deeper than kMaxScriptDepth, so nothing downstream recurses further than that).
  bool in_string = false, escaped = false;
  int depth = 0;
  for (std::size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (in_string) {
      if (escaped)
        escaped = false;
      else if (c == '\\')
        escaped = true;
      else if (c == '"')
        in_string = false;
      continue;
    }
    if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > kMaxScriptDepth)
        return refuse(ScriptLineProblem::too_deep,
                      fmt::format("expected at most {} levels of nested [ ] and {{ }}, got a level {} at byte {}: '{}'", kMaxScriptDepth, depth, i,
                                  excerpt_near(line, i)));
    } else if (c == ']' || c == '}') {
      if (depth > 0) --depth;  // a stray one is the parser's to report
    } else if (token_char(c)) {
      std::size_t end = i;
      while (end < line.size() && token_char(line[end])) ++end;
      const std::string_view token = line.substr(i, end - i);
      if (non_finite_literal(token))
        return refuse(ScriptLineProblem::non_finite,
                      fmt::format("expected a finite number (JSON has no NaN or Infinity), got '{}' at byte {}", script_excerpt(token), i));
      i = end - 1;
    }
  }
  return {};
}

std::optional<json> decode_script_line(std::string_view line, std::string& error, ScriptLineProblem* problem) {
  auto fail = [&](ScriptLineCheck c) -> std::optional<json> {
    if (problem) *problem = c.problem;
    error = std::move(c.error);
    return std::nullopt;
  };
  ScriptLineCheck check = check_script_line(line);
  if (!check.ok()) return fail(std::move(check));
  try {
    json j = json::parse(line.begin(), line.end());
    if (problem) *problem = ScriptLineProblem::none;
    error.clear();
    return j;
  } catch (const json::out_of_range& e) {
    // 406: "number overflow parsing '1e999'": the number is between the quotes.
    const std::string_view w = e.what();
    const std::size_t open = w.find('\''), close = w.rfind('\'');
    const std::string number = open != std::string_view::npos && close > open ? script_excerpt(w.substr(open + 1, close - open - 1)) : parser_detail(e);
    return fail(refuse(ScriptLineProblem::number_out_of_range,
                       fmt::format("expected a number a double holds (magnitude below 1.8e308), got '{}'", number)));
  } catch (const json::exception& e) {
    return fail(refuse(ScriptLineProblem::not_json,
                       fmt::format("expected one JSON object per line (docs/api.md), got '{}' ({})", script_excerpt(line), parser_detail(e))));
  }
}

std::optional<double> script_time_s(const json& t, std::string& error) {
  constexpr const char* expected = "\"t_s\": expected seconds since the script started, a finite number in [0, 1e6]";
  static_assert(kMaxScriptTimeS == 1e6, "the message names the bound");
  if (!t.is_number()) {
    error = fmt::format("{}, got {} {}", expected, t.type_name(), script_excerpt(t.dump(-1, ' ', false, json::error_handler_t::replace)));
    return std::nullopt;
  }
  const double s = t.get<double>();
  if (!(s >= 0 && s <= kMaxScriptTimeS)) {  // also NaN
    error = fmt::format("{}, got {}", expected, s);
    return std::nullopt;
  }
  return s;
}

bool read_script_line(std::istream& in, ScriptLineRead& out, std::size_t max_bytes) {
  out.text.clear();
  out.bytes = 0;
  out.too_long = false;
  if (!in.good()) return false;
  std::streambuf* buf = in.rdbuf();
  if (buf == nullptr) {
    in.setstate(std::ios::badbit);
    return false;
  }
  bool any = false;
  try {
    while (true) {
      const int c = buf->sbumpc();
      if (c == std::char_traits<char>::eof()) {
        in.setstate(std::ios::eofbit);
        return any;
      }
      any = true;
      if (c == '\n') return true;
      ++out.bytes;
      if (out.too_long) continue;  // read on to the end of the line, keeping nothing
      if (out.text.size() < max_bytes) {
        out.text.push_back(static_cast<char>(c));
      } else {
        out.too_long = true;
        out.text.resize(std::min(out.text.size(), 2 * kScriptExcerptBytes));  // enough for the message
        out.text.shrink_to_fit();
      }
    }
  } catch (...) {
    in.setstate(std::ios::badbit);  // rethrows when the stream asks for exceptions on badbit
    return false;
  }
}

}  // namespace telearm::station
