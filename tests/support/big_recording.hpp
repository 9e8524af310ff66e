// A recordings database with many sessions (each with events and samples), written through the
// real Recorder: what the `sessions` e-stop attack used (tests/security, bench/bench_estop.cpp).
#pragma once

#include "telearm/station/recorder.hpp"

#include <string>

namespace telearm::testing {

inline void make_big_recording(const std::string& path, int sessions, const std::string& robot) {
  Recorder rec(path);
  for (int s = 0; s < sessions; ++s) {
    rec.begin_session("thesis-5dof", robot, "load " + std::to_string(s));
    for (int k = 0; k < 20; ++k) {
      rec.record_event(0.01 * k, "state", "ARMED -> MOVING");
      RecordedSample r;
      r.t_s = 0.01 * k;
      r.dof = 5;
      rec.record(r);
    }
    rec.flush();
  }
}

}  // namespace telearm::testing
