// bench_station.cpp — the Station's control loop running for real (threads, sleeps, the sim
// backend's protocol session to the firmware core in-process), not a timed unit test:
//   station/loop_1khz_sim    1 kHz loop while an operator streams joint jogs at 100 Hz; counters:
//                            wake-up jitter p99 and cycle time p99/max (µs), overruns per 1000 cycles
//   station/loop_100hz_sim   the same at the default 100 Hz
//   station/loop_500hz_sim   the same at 500 Hz (issue 4's jitter figure)
//   station/handle_joint_target   one operator message through Station::handle (parse, validate,
//                            post to the loop): the API's cost per message
//   station/input_to_frame_500hz  operator input to the device's ACK of the frame carrying it: a
//                            gripper command (it reaches the pulses in the first tick, with no
//                            acceleration ramp to hide the moment) through handle -> inbox ->
//                            control tick (servo step, calibration) -> send_pulses -> sender ->
//                            SET_TARGETS written -> firmware core -> ACK back. An upper bound on
//                            input-to-frame-written; counters p50/p99/max in ms
//   station/input_to_frame_1khz   the same with the loop at 1 kHz
#include <benchmark/benchmark.h>

#include "telearm/model/builtin_models.hpp"
#include "telearm/station/station.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <thread>
#include <vector>

namespace {

using namespace telearm;
using namespace std::chrono_literals;
using nlohmann::json;

std::unique_ptr<station::Station> armed_station(double rate_hz) {
  const RobotModel model = thesis_5dof_model();
  station::StationOptions o;
  o.rate_hz = rate_hz;
  auto st = std::make_unique<station::Station>(model, Calibration::thesis_default(model), station::make_backend("sim", {}), o);
  st->start(5s);
  st->handle({{"type", "arm"}});
  return st;
}

void loop(benchmark::State& state, double rate_hz) {
  auto st = armed_station(rate_hz);
  const station::StationSnapshot start = st->snapshot();
  int k = 0;
  for (auto _ : state) {
    // 100 ms of operation: a jog back and forth on the base, sent every 10 ms.
    for (int i = 0; i < 10; ++i, ++k) {
      const double v = (k / 50) % 2 ? -20.0 : 20.0;
      st->handle({{"type", "joint_jog"}, {"deg_s", {v, 0, 0, 0, 0}}});
      std::this_thread::sleep_for(10ms);
    }
  }
  const station::StationSnapshot end = st->snapshot();
  st->stop();
  const double ticks = static_cast<double>(end.ticks - start.ticks);
  state.counters["jitter_p99_us"] = end.jitter_p99_us;
  state.counters["cycle_p99_us"] = end.cycle_p99_us;
  state.counters["cycle_max_us"] = end.cycle_max_us;
  state.counters["overruns_per_1000"] = ticks > 0 ? 1000.0 * static_cast<double>(end.overruns - start.overruns) / ticks : 0;
  state.counters["rate_hz"] = ticks / (static_cast<double>(state.iterations()) * 0.1);
}

void BM_station_loop_1khz(benchmark::State& state) { loop(state, 1000); }
void BM_station_loop_100hz(benchmark::State& state) { loop(state, 100); }
void BM_station_loop_500hz(benchmark::State& state) { loop(state, 500); }

void input_to_frame(benchmark::State& state, double rate_hz) {
  auto st = armed_station(rate_hz);
  const Calibration& cal = st->calibration();
  const station::StationOptions o;
  std::vector<double> ms;
  bool open = false;
  std::mt19937 rng(4242);
  std::uniform_int_distribution<int> pause_us(500, 3500);
  for (auto _ : state) {
    open = !open;
    const double servo_deg = open ? o.gripper_open_servo_deg : o.gripper_closed_servo_deg;
    const auto want = static_cast<std::uint16_t>(std::lround(cal.pulse_us(servo_deg)));
    const auto ch = static_cast<std::size_t>(cal.gripper_channel);
    const auto t0 = std::chrono::steady_clock::now();
    st->handle({{"type", "gripper"}, {"open", open ? 1 : 0}});
    // Poll without spinning (the ACK's own timestamp is the measurement, not this loop's).
    for (;;) {
      const station::BackendStatus b = st->backend().status();
      if (b.acked_us[ch] == want && b.acked_at > t0) {
        const double s = std::chrono::duration<double>(b.acked_at - t0).count();
        state.SetIterationTime(s);
        ms.push_back(s * 1e3);
        break;
      }
      if (std::chrono::steady_clock::now() - t0 > 2s) {
        state.SkipWithError("no ACK of the new gripper pulse within 2 s");
        st->stop();
        return;
      }
      std::this_thread::sleep_for(100us);
    }
    // A seeded random pause, so inputs land at every phase of the loop's period.
    std::this_thread::sleep_for(std::chrono::microseconds(pause_us(rng)));
  }
  st->stop();
  std::sort(ms.begin(), ms.end());
  const auto at = [&](double p) { return ms[std::min(ms.size() - 1, static_cast<std::size_t>(p * static_cast<double>(ms.size())))]; };
  state.counters["p50_ms"] = at(0.5);
  state.counters["p99_ms"] = at(0.99);
  state.counters["max_ms"] = ms.back();
}
void BM_input_to_frame_500hz(benchmark::State& state) { input_to_frame(state, 500); }
void BM_input_to_frame_1khz(benchmark::State& state) { input_to_frame(state, 1000); }

void BM_station_handle(benchmark::State& state) {
  auto st = armed_station(100);
  const json m = {{"type", "joint_target"}, {"deg", {10, 85, 5, 90, 0}}};
  for (auto _ : state) benchmark::DoNotOptimize(st->handle(m));
  st->stop();
}

}  // namespace

BENCHMARK(BM_station_loop_1khz)->Name("station/loop_1khz_sim")->Iterations(30)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_station_loop_100hz)->Name("station/loop_100hz_sim")->Iterations(30)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_station_loop_500hz)->Name("station/loop_500hz_sim")->Iterations(30)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_input_to_frame_500hz)->Name("station/input_to_frame_500hz")->Iterations(500)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_input_to_frame_1khz)->Name("station/input_to_frame_1khz")->Iterations(500)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_station_handle)->Name("station/handle_joint_target")->Unit(benchmark::kMicrosecond);
