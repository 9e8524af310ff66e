// bench_link.cpp — sustained acknowledged SET_TARGETS rate against the real firmware ELF running
// in telearm-avrsim at 115200 baud, paced to the wall clock (so the numbers are those of a real
// ATmega328P link), with the session's RTT p50/p99 as counters. Skips when the simulator or the
// firmware was not built.
//   link/ack_rate_avrsim          stop-and-wait: each SET_TARGETS waits for its ACK
//   link/ack_rate_avrsim_window4  streaming with up to 4 unacknowledged frames (teleoperation)
#include <benchmark/benchmark.h>

#include <deque>
#include <filesystem>
#include <future>
#include <memory>

#include "telearm/link/serial_transport.hpp"
#include "telearm/link/session.hpp"
#include "telearm/link/simulated_arm.hpp"

#ifndef TELEARM_AVRSIM_EXE
#define TELEARM_AVRSIM_EXE ""
#endif
#ifndef TELEARM_FIRMWARE_ELF
#define TELEARM_FIRMWARE_ELF ""
#endif

namespace {

namespace link = telearm::link;
namespace proto = telearm::protocol;
using namespace std::chrono_literals;

struct ArmedLink {
  std::unique_ptr<link::SimulatedArm> sim;
  std::unique_ptr<link::Session> session;
  std::string error;
};

// One simulator + armed session per benchmark, created on first use.
std::unique_ptr<ArmedLink> open_armed(std::size_t window) {
  auto l = std::make_unique<ArmedLink>();
  if (!std::filesystem::exists(TELEARM_AVRSIM_EXE) || !std::filesystem::exists(TELEARM_FIRMWARE_ELF)) {
    l->error = "telearm-avrsim or the firmware ELF was not built";
    return l;
  }
  try {
    link::SimulatedArmOptions so;
    so.avrsim_exe = TELEARM_AVRSIM_EXE;
    so.firmware_elf = TELEARM_FIRMWARE_ELF;
    so.speed = 1.0;  // real time: 115200 baud as on the chip
    l->sim = std::make_unique<link::SimulatedArm>(so);
    link::SessionOptions opt;
    opt.max_in_flight = window;
    l->session = std::make_unique<link::Session>(link::serial_factory(l->sim->pty(), 115200), opt);
    l->session->wait_connected(5s);
    if (!l->session->arm().ok()) l->error = "ARM failed";
  } catch (const std::exception& e) {
    l->error = e.what();
  }
  return l;
}

proto::SetTargets targets_for(std::int64_t i) {
  proto::SetTargets t;
  t.count = 6;
  for (std::size_t s = 0; s < 6; ++s) t.target_us[s] = static_cast<std::uint16_t>(1450 + (i + static_cast<std::int64_t>(s)) % 100);
  return t;
}

void report(benchmark::State& state, link::Session& s, std::int64_t acked, std::int64_t failed) {
  const auto st = s.stats();
  state.counters["acked_hz"] = benchmark::Counter(static_cast<double>(acked), benchmark::Counter::kIsRate);
  state.counters["failed"] = static_cast<double>(failed);
  state.counters["rtt_p50_ms"] = st.rtt.p50_ms;
  state.counters["rtt_p99_ms"] = st.rtt.p99_ms;
  state.counters["rtt_max_ms"] = st.rtt.max_ms;
  state.counters["retransmits"] = static_cast<double>(st.retransmits);
  state.counters["device_crc_errors"] = st.device_crc_errors;
}

void BM_AckRateStopAndWait(benchmark::State& state) {
  static auto l = open_armed(1);
  if (!l->error.empty()) {
    state.SkipWithError(l->error.c_str());
    return;
  }
  std::int64_t i = 0, acked = 0, failed = 0;
  for (auto _ : state) {
    const auto r = l->session->set_targets(targets_for(i++));
    (r.ok() ? acked : failed)++;
  }
  report(state, *l->session, acked, failed);
}

void BM_AckRateWindow4(benchmark::State& state) {
  static auto l = open_armed(4);
  if (!l->error.empty()) {
    state.SkipWithError(l->error.c_str());
    return;
  }
  std::int64_t i = 0, acked = 0, failed = 0;
  std::deque<std::future<link::CommandResult>> q;
  for (auto _ : state) {
    q.push_back(l->session->submit_targets(targets_for(i++)));  // waits for a window slot
    while (!q.empty() && q.front().wait_for(0s) == std::future_status::ready) {
      (q.front().get().ok() ? acked : failed)++;
      q.pop_front();
    }
  }
  for (auto& f : q) (f.get().ok() ? acked : failed)++;
  report(state, *l->session, acked, failed);
}

}  // namespace

BENCHMARK(BM_AckRateStopAndWait)->Name("link/ack_rate_avrsim")->Iterations(2000)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_AckRateWindow4)->Name("link/ack_rate_avrsim_window4")->Iterations(2000)->UseRealTime()->Unit(benchmark::kMillisecond);
