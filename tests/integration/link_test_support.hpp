// link_test_support.hpp — shared pieces of the link integration suites: starting the real
// firmware (or the thesis re-creation) in telearm-avrsim, collecting its measured pulses, and the
// standard servo map the CLI uses.
#pragma once

#include <chrono>
#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include "avrsim_process.hpp"

namespace telearm::test {

using namespace std::chrono_literals;

// One "pulses" line: simulated time and the six measured widths (nullopt = no pulse).
struct PulseSample {
  double t_s = 0;
  std::optional<double> us[6];
};

inline std::optional<PulseSample> to_sample(const nlohmann::json& j) {
  if (j.value("event", "") != "pulses") return std::nullopt;
  PulseSample s;
  s.t_s = j.at("t_s").get<double>();
  const auto& p = j.at("pulse_us");
  for (std::size_t i = 0; i < 6; ++i)
    if (!p.at(i).is_null()) s.us[i] = p.at(i).get<double>();
  return s;
}

// Starts the simulator and returns its pty; fails the test (throws) when it does not start.
inline std::string start_sim(AvrsimProcess& sim) {
  auto ready = sim.next_event("ready", 15s);
  if (!ready) throw std::runtime_error("telearm-avrsim did not start: " + sim.stderr_text());
  return ready->at("pty").get<std::string>();
}

// Reads pulse lines until pred(sample) holds or the timeout passes; every sample is appended.
template <class Pred>
bool collect_until(AvrsimProcess& sim, std::vector<PulseSample>& out, Pred pred, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    auto j = sim.next_json(std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()));
    if (!j) return false;
    if (auto s = to_sample(*j)) {
      out.push_back(*s);
      if (pred(*s)) return true;
    }
  }
  return false;
}

// The CLI's standard servo map (apps/telearm/link_commands.cpp): 0..180 deg -> 544..2400 us.
inline double v1_pulse_for_deg(double deg) { return std::lround(544.0 + deg * 1856.0 / 180.0); }
// The Arduino Servo library's map() as the thesis firmware uses it (integer, truncating).
inline double thesis_pulse_for_deg(int deg) { return 544 + static_cast<long>(deg) * 1856 / 180; }

}  // namespace telearm::test
