// One `telearm script` input line, from raw bytes to a JSON message (docs/api.md): the checks
// that must come before nlohmann::json sees the text (size, UTF-8, nesting depth, NaN/Infinity
// literals), the parse itself, the "t_s" range, and the bounded line reader. ScriptRunner, the
// unit tests and the fuzz target (tests/fuzz/fuzz_script_line.cpp) all call these same functions,
// so what is tested is what runs.
//
// Why the pre-parse checks: nlohmann throws for a number beyond double range and for invalid
// UTF-8 (also later, when an error message quoting the input is dumped), and deep nesting grows
// its recursive structures until the stack overflows. Every refusal is an error text that begins
// with the problem's name (to_string(ScriptLineProblem)) and says what was expected and what came.
#pragma once

#include <nlohmann/json.hpp>

#include <cstddef>
#include <iosfwd>
#include <optional>
#include <string>
#include <string_view>

namespace telearm::station {

inline constexpr std::size_t kMaxScriptLineBytes = std::size_t{1} << 20;  // 1 MiB
inline constexpr int kMaxScriptDepth = 64;            // nested [ ] and { } levels
inline constexpr double kMaxScriptTimeS = 1e6;        // "t_s" bound (11.6 days; far below a duration's range)
inline constexpr std::size_t kScriptExcerptBytes = 80;  // input quoted in an error at most this long

enum class ScriptLineProblem { none, too_long, not_utf8, too_deep, non_finite, not_json, number_out_of_range };

/// The name every error text of that problem begins with ("" for none).
const char* to_string(ScriptLineProblem p);

struct ScriptLineCheck {
  ScriptLineProblem problem = ScriptLineProblem::none;
  std::string error;  // empty when problem == none
  [[nodiscard]] bool ok() const { return problem == ScriptLineProblem::none; }
};

/// The checks before parsing, on the raw text only (never recursive): the size limit, UTF-8, no
/// NUL byte, bracket depth outside strings, and NaN / Infinity literals outside strings.
ScriptLineCheck check_script_line(std::string_view line);

/// The refusal of a line of `bytes` bytes (over kMaxScriptLineBytes) that began with `head`.
ScriptLineCheck script_line_too_long(std::size_t bytes, std::string_view head);

/// check_script_line, then the parse. Never throws for any input: a refused line gives nullopt,
/// `error` (non-empty, beginning with to_string(problem)) and, if asked, the problem.
std::optional<nlohmann::json> decode_script_line(std::string_view line, std::string& error,
                                                 ScriptLineProblem* problem = nullptr);

/// `text` quoted for an error message: valid UTF-8 as it is, any other byte (and control
/// characters) as \xNN, cut on a character boundary to at most `max_bytes` written, with
/// "... (N bytes)" (N: the whole text's size) after a cut. The result is always valid UTF-8.
std::string script_excerpt(std::string_view text, std::size_t max_bytes = kScriptExcerptBytes);

/// The "t_s" field: seconds since the script started, a finite number in [0, kMaxScriptTimeS].
/// nullopt and `error` ("\"t_s\": expected ..., got ...") otherwise.
std::optional<double> script_time_s(const nlohmann::json& t, std::string& error);

/// One line read by read_script_line: at most `max_bytes` are kept; a longer line is read to its
/// end and discarded as it goes (`text` keeps only its first bytes, for the error message).
struct ScriptLineRead {
  std::string text;
  std::size_t bytes = 0;  // the whole line's length, without the '\n'
  bool too_long = false;
};

/// Reads up to and including the next '\n' (a last line without one counts). False at the end
/// of the stream with nothing read; the stream's state tells an error (bad()) from the end.
bool read_script_line(std::istream& in, ScriptLineRead& out, std::size_t max_bytes = kMaxScriptLineBytes);

}  // namespace telearm::station
