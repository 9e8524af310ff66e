// libFuzzer target: the `telearm script` line decoder (script_line.hpp: decode_script_line, the
// function ScriptRunner calls for every line) on arbitrary bytes. Checks that it never throws;
// that it agrees with nlohmann's own acceptor (json::accept, which builds nothing and does not
// recurse) except where the depth limit refuses more; that an accepted line re-dumps and
// re-decodes to the same JSON; that a refused one has an error that begins with its class name,
// is printable (nlohmann's strict dump, which throws on invalid UTF-8) and short (input is only
// quoted in excerpts). Also the "t_s" check on accepted objects, the excerpt cutter, and the
// bounded line reader over the same bytes.
#include <cstddef>
#include <cstdint>
#include <sstream>
#include <string>
#include <string_view>

#include "fuzz/fuzz_invariant.hpp"
#include "telearm/station/script_line.hpp"

using nlohmann::json;
namespace st = telearm::station;

namespace {

bool printable(const std::string& s) {
  try {
    (void)json(s).dump();
    return true;
  } catch (const json::exception&) {
    return false;
  }
}

int depth_of(const json& j) {
  int d = 0;
  if (j.is_structured())
    for (const json& e : j) d = std::max(d, depth_of(e));
  return j.is_structured() ? d + 1 : 0;
}

void check_refusal(std::string_view line, const std::string& error, st::ScriptLineProblem p, bool nlohmann_accepts) {
  INVARIANT(p != st::ScriptLineProblem::none, "refused without a problem");
  INVARIANT(!error.empty(), "refused with an empty error");
  const std::string name = st::to_string(p);
  INVARIANT(error.rfind(name + ": expected", 0) == 0, "error does not begin with its class '%s': %s", name.c_str(), error.c_str());
  INVARIANT(printable(error), "error is not valid UTF-8 (class %s)", name.c_str());
  INVARIANT(error.size() < 600, "error of %zu bytes for a %zu-byte line (class %s)", error.size(), line.size(), name.c_str());
  // What nlohmann takes, only the limits may refuse (not UTF-8, NaN, overflow: nlohmann refuses
  // too); after a NUL byte (which nlohmann takes for the end of the input) anything.
  const bool nul = line.find('\0') != std::string_view::npos;
  INVARIANT(!nlohmann_accepts || p == st::ScriptLineProblem::too_deep || p == st::ScriptLineProblem::too_long || nul,
            "refused as '%s' what nlohmann accepts: %s", name.c_str(), error.c_str());
}

void check_acceptance(std::string_view line, const json& j) {
  std::string dumped;
  try {
    dumped = j.dump();
  } catch (const json::exception& e) {
    INVARIANT(false, "accepted line does not dump: %s", e.what());
  }
  std::string error;
  const std::optional<json> again = st::decode_script_line(dumped, error);
  INVARIANT(again.has_value(), "re-dumped line refused: %s", error.c_str());
  INVARIANT(*again == j, "re-decoded JSON differs: %s", dumped.c_str());
  INVARIANT(depth_of(j) <= st::kMaxScriptDepth, "accepted depth %d", depth_of(j));
  if (j.is_object() && j.contains("t_s")) {
    const std::optional<double> t = st::script_time_s(j["t_s"], error);
    if (t) {
      INVARIANT(*t >= 0 && *t <= st::kMaxScriptTimeS, "t_s %g accepted", *t);
    } else {
      INVARIANT(error.rfind("\"t_s\": expected", 0) == 0 && printable(error), "t_s error: %s", error.c_str());
    }
  }
  (void)line;
}

void check_reader(std::string_view bytes) {
  constexpr std::size_t kMax = 64;  // small, so the fuzzer reaches over-long lines
  std::istringstream in{std::string(bytes)};
  st::ScriptLineRead r;
  std::size_t consumed = 0;
  while (st::read_script_line(in, r, kMax)) {
    const std::string_view original = bytes.substr(consumed, r.bytes);
    INVARIANT(r.too_long == (r.bytes > kMax), "too_long %d for %zu bytes", r.too_long, r.bytes);
    if (r.too_long)
      INVARIANT(original.substr(0, r.text.size()) == r.text && r.text.size() <= 2 * st::kScriptExcerptBytes, "over-long head");
    else
      INVARIANT(original == r.text, "line at byte %zu read differently", consumed);
    consumed += r.bytes;
    if (consumed < bytes.size()) {
      INVARIANT(bytes[consumed] == '\n', "line at byte %zu does not end at a newline", consumed);
      ++consumed;
    }
  }
  INVARIANT(consumed == bytes.size() && !in.bad(), "reader stopped at %zu of %zu bytes", consumed, bytes.size());
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view line(reinterpret_cast<const char*>(data), size);
  std::string error;
  st::ScriptLineProblem problem = st::ScriptLineProblem::none;
  std::optional<json> j;
  try {
    j = st::decode_script_line(line, error, &problem);
  } catch (const std::exception& e) {
    INVARIANT(false, "decode threw: %s", e.what());
  }
  const bool nlohmann_accepts = json::accept(line.begin(), line.end());
  if (j) {
    INVARIANT(problem == st::ScriptLineProblem::none && error.empty(), "accepted with an error: %s", error.c_str());
    INVARIANT(nlohmann_accepts, "accepted what nlohmann refuses");
    check_acceptance(line, *j);
  } else {
    check_refusal(line, error, problem, nlohmann_accepts);
  }
  // The excerpt, cut at a size the input chooses: printable, never more input than asked.
  const std::size_t max = size > 0 ? data[0] % 96 : 0;
  const std::string e = st::script_excerpt(line, max);
  INVARIANT(printable(e), "excerpt not valid UTF-8 (max %zu)", max);
  INVARIANT(e.size() <= max + 32, "excerpt of %zu bytes for max %zu", e.size(), max);  // "... (N bytes)"
  check_reader(line);
  return 0;
}
