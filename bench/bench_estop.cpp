// bench_estop.cpp — e-stop reply latency under load (docs/api.md "E-stop"), the real Station
// (sim backend: the firmware core behind a real protocol session) behind the real WebServer,
// clients over loopback:
//   estop/flood_2khz          another client (the lease holder) sends joint_jog at 2 kHz
//   estop/silent_device_arm   the device stops answering (its link stalled) while the holder
//                             sends arm, then reset, so the device thread always waits on it
//   estop/sessions_1000       four observers send `sessions` on a database of 1000 recorded
//                             sessions as fast as the server lets them
// Each: 200 e-stops from a third client, 5 ms apart; latency = send -> reply read by that
// client (so it includes both loopback hops; the server-side share is smaller).
// Target: p99 <= 5 ms in every case.
#include <benchmark/benchmark.h>

#include "big_recording.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/server/web_server.hpp"
#include "telearm/station/recorder.hpp"
#include "telearm/station/station.hpp"
#include "ws_test_client.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <thread>
#include <unistd.h>

namespace {

using namespace telearm;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using json = nlohmann::json;

double pct(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))];
}

enum class Load { flood, silent_device, sessions };

void run(benchmark::State& state, Load load) {
  const std::string db = (std::filesystem::temp_directory_path() / ("telearm_bench_estop_" + std::to_string(::getpid()) + ".sqlite")).string();
  if (load == Load::sessions) telearm::testing::make_big_recording(db, 1000, "sim");
  const RobotModel model = thesis_5dof_model();
  station::StationOptions so;
  if (load == Load::sessions) so.recording_db = db;
  station::Station st(model, Calibration::thesis_default(model), station::make_backend("sim", {}), so);
  st.start(5s);
  server::ServerOptions o;
  o.port = 0;
  server::WebServer server(o, st);
  const unsigned short port = server.start();
  const std::string target = "/ws?token=" + server.token();

  telearm::testing::WsClient holder, panel;
  holder.connect(port, target);
  panel.connect(port, target);
  std::vector<std::unique_ptr<telearm::testing::WsClient>> observers;
  holder.send({{"type", "lease"}, {"action", "take"}, {"id", "lease"}});
  holder.wait_reply("lease");
  if (load != Load::sessions) {
    holder.send({{"type", "arm"}, {"id", "arm"}});
    holder.wait_reply("arm", 3s);
  }
  if (load == Load::silent_device) st.backend().test_hooks()->stall_link(true);

  if (load == Load::sessions)
    for (int k = 0; k < 4; ++k) {
      observers.push_back(std::make_unique<telearm::testing::WsClient>());
      observers.back()->connect(port, target);
    }

  std::atomic<bool> stop{false};
  std::thread loader([&] {
    int n = 0, sent = 0;
    auto next = Clock::now();
    while (!stop) {
      switch (load) {
        case Load::flood:
          holder.send({{"type", "joint_jog"}, {"deg_s", {1, 0, 0, 0, 0}}});
          next += 500us;
          break;
        case Load::silent_device:
          holder.send({{"type", n++ == 0 ? "arm" : "reset"}});  // each waits on the mute device
          next += 50ms;
          break;
        case Load::sessions:
          for (auto& c : observers) c->send({{"type", "sessions"}});
          next += 250ms;  // the server's per-client rate limit
          break;
      }
      if (++sent % 256 == 0) holder.clear();  // replies and states pile up otherwise
      std::this_thread::sleep_until(next);
    }
  });
  std::vector<double> ms;
  for (auto _ : state) {
    ms.clear();
    for (int k = 0; k < 200; ++k) {
      const std::string id = fmt::format("e{}", k);  // not "e" + to_string: GCC 12 -Wrestrict false positive
      const auto t0 = Clock::now();
      panel.send({{"type", "estop"}, {"id", id}});
      if (panel.wait_reply(id, 5s)) ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
      panel.clear();
      std::this_thread::sleep_for(5ms);
    }
  }
  stop = true;
  loader.join();
  state.counters["p50_ms"] = pct(ms, 0.50);
  state.counters["p99_ms"] = pct(ms, 0.99);
  state.counters["max_ms"] = pct(ms, 1.0);
  state.counters["replies"] = static_cast<double>(ms.size());
  if (load == Load::silent_device) st.backend().test_hooks()->stall_link(false);
  server.stop();
  st.stop();
  std::filesystem::remove(db);
  std::filesystem::remove(db + "-wal");
  std::filesystem::remove(db + "-shm");
}

void BM_EstopFlood(benchmark::State& s) { run(s, Load::flood); }
void BM_EstopSilentDevice(benchmark::State& s) { run(s, Load::silent_device); }
void BM_EstopSessions(benchmark::State& s) { run(s, Load::sessions); }

}  // namespace

BENCHMARK(BM_EstopFlood)->Name("estop/flood_2khz")->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_EstopSilentDevice)->Name("estop/silent_device_arm")->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_EstopSessions)->Name("estop/sessions_1000")->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
