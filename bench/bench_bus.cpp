// bench_bus.cpp — one control cycle on a servo bus (issue 13): SYNC_WRITE of six Goal_Position +
// SYNC_READ of six Present_Position, by the real BusClient over a real pty to the in-process
// BusEmulator (src/telearm/bus/emulator.hpp: six STS3215 or XL430, the replies timed as on a
// 1 Mbps wire, 10 µs a byte, after each servo's Return_Delay_Time — set to 0 as LeRobot does).
// The host -> servo direction costs no wire time on a pty: a real adapter adds about 0.3 ms
// for the two instructions at 1 Mbps.
//   bus/cycle/<protocol>     back to back: cycle time p50 / p99 / max, missed replies
//   bus/rate/<protocol>/<hz> paced at hz for 2 s: cycles late by more than a period, missed
//                            replies; held = 1 when both are 0 (the rate a loop can keep)
// For comparison: LeRobot's teleoperation loop runs at 60 Hz by default.
#include <benchmark/benchmark.h>

#include "emulated_bus.hpp"
#include "telearm/bus/bus_client.hpp"
#include "telearm/bus/control_table.hpp"
#include "telearm/bus/emulator.hpp"
#include "telearm/link/serial_transport.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace {

using namespace telearm;
using Clock = std::chrono::steady_clock;

double pct(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))];
}

// Six emulated servos on a pty (tests/support/emulated_bus.hpp); the client opens it like a USB adapter.
struct Bus {
  explicit Bus(bus::Protocol protocol) : pty(options(protocol)) {
    for (std::uint8_t id : ids) pty.emulator.poke(id, "Return_Delay_Time", 0);
    transport = link::serial_factory(pty.pty, 1'000'000)();
    bus::BusClientOptions o;
    o.protocol = protocol;
    client = std::make_unique<bus::BusClient>(*transport, o);
    const bus::ModelInfo& m = pty.emulator.model();
    goal = &m.require("Goal_Position");
    present = &m.require("Present_Position");
  }
  static bus::EmulatorOptions options(bus::Protocol protocol) {
    bus::EmulatorOptions o;
    o.protocol = protocol;
    o.model = protocol == bus::Protocol::feetech ? "sts3215" : "xl430-w250";
    o.ids = {1, 2, 3, 4, 5, 6};
    return o;
  }
  // One cycle; returns the replies that did not come (after the client's retries).
  int cycle(int k) {
    std::array<bus::IdValue, 6> goals;
    for (std::size_t i = 0; i < goals.size(); ++i)
      goals[i] = {ids[i], bus::encode_register(*goal, 2048 + static_cast<int>(100 * std::sin(0.01 * k + static_cast<double>(i))))};
    client->sync_write(goal->address, goal->size, goals);
    const auto replies = client->sync_read(present->address, present->size, ids);
    return static_cast<int>(std::count_if(replies.begin(), replies.end(), [](const bus::ServoReply& r) { return !r.ok(); }));
  }

  std::array<std::uint8_t, 6> ids{1, 2, 3, 4, 5, 6};
  telearm::testing::EmulatedBus pty;
  std::unique_ptr<link::Transport> transport;
  std::unique_ptr<bus::BusClient> client;
  const bus::Register* goal = nullptr;
  const bus::Register* present = nullptr;
};

void cycle(benchmark::State& state, bus::Protocol protocol) {
  Bus b(protocol);
  std::vector<double> us;
  int missed = 0, k = 0;
  for (auto _ : state) {
    const auto t0 = Clock::now();
    missed += b.cycle(k++);
    us.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
  }
  state.counters["p50_us"] = pct(us, 0.50);
  state.counters["p99_us"] = pct(us, 0.99);
  state.counters["max_us"] = pct(us, 1.0);
  state.counters["missed"] = missed;
  state.counters["retries"] = static_cast<double>(b.client->stats().retries);
}

void rate(benchmark::State& state, bus::Protocol protocol) {
  const double hz = static_cast<double>(state.range(0));
  const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / hz));
  Bus b(protocol);
  int missed = 0, late = 0, cycles = 0;
  for (auto _ : state) {
    auto next = Clock::now();
    const auto end = next + std::chrono::seconds(2);
    while (next < end) {
      missed += b.cycle(cycles++);
      next += period;
      const auto now = Clock::now();
      if (now > next + period) {
        ++late;
        next = now;  // a late cycle is counted once; the loop does not try to catch up
      }
      std::this_thread::sleep_until(next);
    }
  }
  state.counters["cycles"] = cycles;
  state.counters["late"] = late;
  state.counters["missed"] = missed;
  state.counters["held"] = (late == 0 && missed == 0) ? 1 : 0;
}

}  // namespace

BENCHMARK_CAPTURE(cycle, feetech, bus::Protocol::feetech)->Name("bus/cycle/feetech")->Iterations(2000)->UseRealTime();
BENCHMARK_CAPTURE(cycle, dynamixel, bus::Protocol::dynamixel)->Name("bus/cycle/dynamixel")->Iterations(2000)->UseRealTime();
BENCHMARK_CAPTURE(rate, feetech, bus::Protocol::feetech)->Name("bus/rate/feetech")->Arg(60)->Arg(200)->Arg(300)->Arg(400)->Arg(500)->Arg(800)
    ->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
