#include "telearm/station/script_runner.hpp"

#include "telearm/station/json_fields.hpp"

#include <fmt/format.h>

#include <cmath>
#include <condition_variable>
#include <deque>
#include <istream>
#include <mutex>
#include <optional>
#include <ostream>
#include <thread>

namespace telearm::station {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

// Lines are read on their own thread so states keep flowing while stdin is quiet.
class LineQueue {
 public:
  explicit LineQueue(std::istream& in) : reader_([this, &in] {
      std::string line;
      while (std::getline(in, line)) {
        std::lock_guard lock(mu_);
        lines_.push_back(std::move(line));
        cv_.notify_all();
      }
      std::lock_guard lock(mu_);
      eof_ = true;
      cv_.notify_all();
    }) {}
  ~LineQueue() { reader_.join(); }
  // A line, or nullopt at the deadline; `eof` tells when nothing more will come.
  std::optional<std::string> pop(Clock::time_point deadline, bool& eof) {
    std::unique_lock lock(mu_);
    cv_.wait_until(lock, deadline, [&] { return !lines_.empty() || eof_; });
    eof = eof_ && lines_.empty();
    if (lines_.empty()) return std::nullopt;
    std::string s = std::move(lines_.front());
    lines_.pop_front();
    return s;
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::string> lines_;
  bool eof_ = false;
  std::thread reader_;
};


}  // namespace

ScriptRunner::ScriptRunner(Station& station, ScriptOptions options) : station_(station), options_(options) {}

ScriptSummary ScriptRunner::run(std::istream& in, std::ostream& out) {
  ScriptSummary summary;
  const Clock::time_point t0 = Clock::now();
  const auto period = options_.state_hz > 0 ? std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / options_.state_hz))
                                            : Clock::duration::max() / 4;
  Clock::time_point next_state = t0 + period;
  std::uint64_t last_seq = 0;
  double last_t = 0;
  auto emit_state = [&](bool force) {
    const StationSnapshot s = station_.snapshot();
    if (!force && s.seq == last_seq) return;
    last_seq = s.seq;
    out << Station::state_to_json(s, station_.model()).dump() << '\n';
    out.flush();
  };
  // Runs until `until` (or pred), reporting states at the configured rate.
  auto report_if_due = [&] {
    const auto now = Clock::now();
    if (now < next_state) return;
    emit_state(false);
    next_state += period;
    if (next_state < now) next_state = now + period;
  };
  auto run_until = [&](Clock::time_point until, const std::function<bool()>& done) {
    while (true) {
      if (done && done()) return true;
      const auto now = Clock::now();
      if (now >= until) return false;
      report_if_due();
      std::this_thread::sleep_until(std::min({until, next_state, now + std::chrono::milliseconds(5)}));
    }
  };
  auto reply = [&](json r, int line) {
    r["line"] = line;
    if (!r.value("ok", false)) ++summary.errors;
    out << r.dump() << '\n';
    out.flush();
  };

  LineQueue lines(in);
  bool eof = false;
  while (!eof) {
    std::optional<std::string> text;
    while (!text && !eof) {  // keep reporting while waiting for input
      text = lines.pop(std::min(next_state, Clock::now() + std::chrono::milliseconds(50)), eof);
      report_if_due();
    }
    if (!text) break;
    const int line = ++summary.lines;
    if (text->find_first_not_of(" \t\r") == std::string::npos) {
      reply({{"type", "reply"}, {"ok", true}, {"note", "empty line"}}, line);
      continue;
    }
    json msg;
    try {
      msg = json::parse(*text);
    } catch (const json::parse_error& e) {
      reply({{"type", "reply"}, {"ok", false}, {"code", "bad_message"}, {"error", fmt::format("line {}: not JSON ({})", line, e.what())}}, line);
      continue;
    }
    json id = msg.is_object() && msg.contains("id") ? msg["id"] : json(nullptr);
    auto error = [&](const std::string& code, const std::string& what) {
      json r = {{"type", "reply"}, {"ok", false}, {"code", code}, {"error", what}};
      if (!id.is_null()) r["id"] = id;
      reply(r, line);
    };
    // The time stamp: apply at t0 + t_s (lines must not go back in time).
    if (msg.is_object() && msg.contains("t_s")) {
      const json& t = msg["t_s"];
      if (!t.is_number() || !std::isfinite(t.get<double>()) || t.get<double>() < 0) {
        error("bad_message", fmt::format("line {}: \"t_s\": expected seconds since the script started (a number >= 0), got {}", line, t.dump()));
        continue;
      }
      const double ts = t.get<double>();
      if (ts < last_t) {
        error("bad_message", fmt::format("line {}: \"t_s\" = {} goes back in time (the previous line had {})", line, ts, last_t));
        continue;
      }
      last_t = ts;
      run_until(t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(ts)), nullptr);
    }
    const std::string type = msg.is_object() && msg.contains("type") && msg["type"].is_string() ? msg["type"].get<std::string>() : "";
    if (type == "wait" || type == "wait_until") {
      try {
        JsonFields f(msg, type, {"type", "id", "t_s"});
        if (type == "wait") {
          const double s = f.number_in("s", 0, 3600);
          f.finish();
          run_until(Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s)), nullptr);
          json r = {{"type", "reply"}, {"ok", true}};
          if (!id.is_null()) r["id"] = id;
          reply(r, line);
          continue;
        }
        const double timeout = f.number_or("timeout_s", 10, 0, 3600);
        std::optional<std::string> want_state;
        bool want_settled = false;
        if (f.has("state")) want_state = f.choice("state", {"CONNECTING", "IDLE", "ARMED", "MOVING", "HOLD", "ESTOP", "LINK_LOST"});
        if (f.has("settled")) {
          if (!f.at("settled").is_boolean() || !f.at("settled").get<bool>()) throw std::invalid_argument("wait_until: \"settled\": expected true");
          want_settled = true;
        }
        f.finish();
        if (!want_state && !want_settled) throw std::invalid_argument("wait_until: expected \"state\" or \"settled\":true");
        const Clock::time_point begun = Clock::now();
        // Look only at snapshots published after the wait began (a command just sent may not
        // have reached the control loop yet).
        const std::uint64_t after = station_.snapshot().seq + 1;
        // Settled must hold for 50 ms: one quiet cycle between two moving ones is not rest.
        std::optional<Clock::time_point> quiet_since;
        const bool ok = run_until(begun + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(timeout)), [&] {
          const StationSnapshot s = station_.snapshot();
          if (s.seq <= after) return false;
          if (want_state && *want_state != to_string(s.state)) return false;
          if (!want_settled) return true;
          if (!is_settled(s)) {
            quiet_since.reset();
            return false;
          }
          if (!quiet_since) quiet_since = Clock::now();
          return Clock::now() - *quiet_since >= std::chrono::milliseconds(50);
        });
        json r = {{"type", "reply"}, {"ok", ok}, {"waited_s", std::chrono::duration<double>(Clock::now() - begun).count()}};
        if (!ok) {
          r["code"] = "timeout";
          r["error"] = fmt::format("line {}: wait_until: not reached within {} s (state {})", line, timeout, to_string(station_.snapshot().state));
        }
        if (!id.is_null()) r["id"] = id;
        reply(r, line);
      } catch (const std::invalid_argument& e) {
        error("bad_message", fmt::format("line {}: {}", line, e.what()));
      }
      continue;
    }
    reply(station_.handle(msg), line);
  }
  run_until(Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(options_.linger_s)), nullptr);
  emit_state(true);
  return summary;
}

bool is_settled(const StationSnapshot& s) {
  if (s.step != motion::StepStatus::holding && s.step != motion::StepStatus::stale_stopping &&
      s.step != motion::StepStatus::limit_reached && s.step != motion::StepStatus::blocked_by_fixture &&
      s.step != motion::StepStatus::unreachable)
    return false;
  if (s.playback == PlaybackState::playing || s.state == StationState::moving) return false;
  for (int i = 0; i < s.dof; ++i) {
    const size_t u = static_cast<size_t>(i);
    if (std::abs(s.q_commanded_rad[u] - s.q_measured_rad[u]) > M_PI / 180) return false;
  }
  return true;
}

}  // namespace telearm::station
