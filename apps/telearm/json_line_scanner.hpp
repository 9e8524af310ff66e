// A strict fast path for the batch modes' one-line JSON objects: {"key": [numbers], "key": bool}.
// It accepts only what nlohmann::json would accept for such a line and produces the same values;
// anything else (escapes, nested values, other types, numbers out of range) makes it return
// false, and the caller parses the line with nlohmann::json for the full checks and messages.
// Why: nlohmann builds a DOM per line and was half the CPU of `telearm ik --batch`.
#pragma once

#include <charconv>
#include <cstddef>
#include <string_view>

namespace telearm::cli {

struct ScannedField {
  std::string_view key;
  bool is_bool = false;
  bool bool_value = false;
  double numbers[16];
  size_t count = 0;
};

struct ScannedLine {
  ScannedField fields[4];
  size_t count = 0;
};

namespace detail {

inline void skip_ws(std::string_view s, size_t& i) {
  while (i < s.size() && (s[i] == ' ' || s[i] == '\t' || s[i] == '\r' || s[i] == '\n')) ++i;
}

inline bool is_digit(char c) { return c >= '0' && c <= '9'; }

// JSON number grammar: -?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?
inline bool scan_number(std::string_view s, size_t& i, double& out) {
  const size_t start = i;
  if (i < s.size() && s[i] == '-') ++i;
  if (i >= s.size()) return false;
  if (s[i] == '0') {
    ++i;
  } else if (is_digit(s[i])) {
    while (i < s.size() && is_digit(s[i])) ++i;
  } else {
    return false;
  }
  if (i < s.size() && s[i] == '.') {
    ++i;
    if (i >= s.size() || !is_digit(s[i])) return false;
    while (i < s.size() && is_digit(s[i])) ++i;
  }
  if (i < s.size() && (s[i] == 'e' || s[i] == 'E')) {
    ++i;
    if (i < s.size() && (s[i] == '+' || s[i] == '-')) ++i;
    if (i >= s.size() || !is_digit(s[i])) return false;
    while (i < s.size() && is_digit(s[i])) ++i;
  }
  const auto r = std::from_chars(s.data() + start, s.data() + i, out);
  return r.ec == std::errc() && r.ptr == s.data() + i;
}

}  // namespace detail

/// True when `line` is exactly one flat object of number arrays and booleans (at most 4 keys,
/// at most 16 numbers each, keys without escapes, no duplicate keys).
inline bool scan_json_line(std::string_view s, ScannedLine& out) {
  using namespace detail;
  out.count = 0;
  size_t i = 0;
  skip_ws(s, i);
  if (i >= s.size() || s[i] != '{') return false;
  ++i;
  skip_ws(s, i);
  if (i < s.size() && s[i] == '}') return false;  // empty object: let the full parser report it
  while (true) {
    if (out.count == 4) return false;
    ScannedField& f = out.fields[out.count];
    f = ScannedField{};
    skip_ws(s, i);
    if (i >= s.size() || s[i] != '"') return false;
    const size_t key_start = ++i;
    while (i < s.size() && s[i] != '"') {
      if (s[i] == '\\' || static_cast<unsigned char>(s[i]) < 0x20) return false;
      ++i;
    }
    if (i >= s.size()) return false;
    f.key = s.substr(key_start, i - key_start);
    for (size_t k = 0; k < out.count; ++k)
      if (out.fields[k].key == f.key) return false;
    ++i;
    skip_ws(s, i);
    if (i >= s.size() || s[i] != ':') return false;
    ++i;
    skip_ws(s, i);
    if (s.substr(i, 4) == "true") {
      f.is_bool = f.bool_value = true;
      i += 4;
    } else if (s.substr(i, 5) == "false") {
      f.is_bool = true;
      i += 5;
    } else if (i < s.size() && s[i] == '[') {
      ++i;
      skip_ws(s, i);
      if (i < s.size() && s[i] == ']') {
        ++i;
      } else {
        while (true) {
          if (f.count == 16) return false;
          if (!scan_number(s, i, f.numbers[f.count])) return false;
          ++f.count;
          skip_ws(s, i);
          if (i < s.size() && s[i] == ',') {
            ++i;
            skip_ws(s, i);
            continue;
          }
          if (i < s.size() && s[i] == ']') {
            ++i;
            break;
          }
          return false;
        }
      }
    } else {
      return false;
    }
    ++out.count;
    skip_ws(s, i);
    if (i < s.size() && s[i] == ',') {
      ++i;
      continue;
    }
    if (i < s.size() && s[i] == '}') {
      ++i;
      break;
    }
    return false;
  }
  skip_ws(s, i);
  return i == s.size();
}

}  // namespace telearm::cli
