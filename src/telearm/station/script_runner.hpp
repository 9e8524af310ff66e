// Scripted operator sessions (`telearm script`, docs/api.md): operator messages as JSON lines on
// an input stream, each applied at its "t_s" (seconds since the script started), the replies and
// the station's states as JSON lines on an output stream — for automation and tests. The same
// messages as the browser sends, plus two that only make sense in a script: `wait` and
// `wait_until`.
#pragma once

#include "telearm/station/station.hpp"

#include <iosfwd>

namespace telearm::station {

struct ScriptOptions {
  double state_hz = 20;    // state lines per second while running (0: only the final state)
  double linger_s = 0.2;   // keep running (and reporting) this long after the last line
};

struct ScriptSummary {
  int lines = 0, errors = 0;  // input lines read, replies with ok == false
};

/// At rest: the step holds (or stopped for a reason), nothing plays, and measured follows
/// commanded within 1 deg on every joint.
bool is_settled(const StationSnapshot& s);

class ScriptRunner {
 public:
  ScriptRunner(Station& station, ScriptOptions options = {});
  /// Runs to the end of `in`. Every input line gets exactly one reply line with its "line"
  /// number; a bad line gets an error reply, changes nothing, and the script goes on: also a
  /// line that is not JSON, not UTF-8, too long, too deep or out of range (script_line.hpp).
  /// Throws, after the final state, when reading `in` failed; the caller stops the station.
  ScriptSummary run(std::istream& in, std::ostream& out);

 private:
  Station& station_;
  ScriptOptions options_;
};

}  // namespace telearm::station
