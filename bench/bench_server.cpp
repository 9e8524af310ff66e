// bench_server.cpp — the station's WebSocket server under a classroom load, over loopback:
//   server/observers50_operator_p99  50 observer clients receive ~3 KB states at 50 Hz while one
//                                    operator (holding the lease) streams joint_jog at 100 Hz.
// Counters: the operator's input-to-reply-written latency as the server measures it (message read
// complete -> reply write complete; server_p50/p99_ms, target p99 <= 5 ms) and as the client sees
// it (send -> reply read; rtt_p50/p99_ms), the observers' state rate, and skipped states.
// The station is the tests' FakeStationApi (tests/support), so only the server is measured.
#include <benchmark/benchmark.h>

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <deque>
#include <functional>
#include <mutex>
#include <memory>
#include <thread>
#include <vector>

#include "fake_station_api.hpp"
#include "telearm/server/web_server.hpp"

namespace {

namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;
using json = nlohmann::json;

// One client on a client-side io_context: handshake (blocking), then an async read loop.
struct BenchClient {
  explicit BenchClient(net::io_context& ioc) : ws(ioc) {}
  void open(unsigned short port, const std::string& token) {
    beast::get_lowest_layer(ws).connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), port));
    beast::get_lowest_layer(ws).socket().set_option(tcp::no_delay(true));
    ws.handshake("127.0.0.1:" + std::to_string(port), "/ws?token=" + token);
  }
  void read_loop() {
    ws.async_read(buf, [this](beast::error_code ec, std::size_t n) {
      if (ec) return;
      on_message(n);
      buf.consume(buf.size());
      read_loop();
    });
  }
  std::function<void(std::size_t)> on_message_hook;
  void on_message(std::size_t n) {
    ++messages;
    if (on_message_hook) on_message_hook(n);
  }
  websocket::stream<beast::tcp_stream> ws;
  beast::flat_buffer buf;
  std::atomic<std::uint64_t> messages{0};
};

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))];
}

void BM_Observers50Operator(benchmark::State& state) {
  constexpr int kObservers = 50;
  telearm::testing::FakeStationApi::Options so;
  so.realistic_state = true;
  telearm::testing::FakeStationApi station(so);
  telearm::server::ServerOptions opt;
  opt.port = 0;
  opt.telemetry_hz = 50;
  telearm::server::WebServer server(opt, station);
  const auto port = server.start();
  const auto state_bytes = json(station.state()).dump().size();

  net::io_context observers_ioc, operator_ioc;
  std::vector<std::unique_ptr<BenchClient>> observers;
  for (int i = 0; i < kObservers; ++i) {
    observers.push_back(std::make_unique<BenchClient>(observers_ioc));
    observers.back()->open(port, server.token());
    observers.back()->read_loop();
  }
  BenchClient op(operator_ioc);
  op.open(port, server.token());
  // Take the lease before the async loop starts.
  op.ws.write(net::buffer(std::string(R"({"type":"lease","action":"take","id":"take"})")));
  for (;;) {
    op.ws.read(op.buf);
    const json j = json::parse(beast::buffers_to_string(op.buf.data()), nullptr, false);
    op.buf.consume(op.buf.size());
    if (j.is_object() && j.value("id", json()) == "take") {
      if (!j.value("ok", false)) {
        state.SkipWithError("could not take the lease");
        return;
      }
      break;
    }
  }

  const std::size_t n_cmd = static_cast<std::size_t>(state.max_iterations);
  std::vector<std::atomic<std::int64_t>> sent_ns(n_cmd + 1);
  std::vector<double> rtt_ms;
  rtt_ms.reserve(n_cmd);
  std::mutex rtt_mu;
  op.on_message_hook = [&](std::size_t n) {
    if (n > 1024) return;  // a state
    const json j = json::parse(beast::buffers_to_string(op.buf.data()), nullptr, false);
    if (!j.is_object() || !j.contains("id") || !j["id"].is_number_unsigned()) return;
    const auto id = j["id"].get<std::size_t>();
    if (id >= sent_ns.size()) return;
    const auto now = Clock::now().time_since_epoch().count();
    std::lock_guard lk(rtt_mu);
    rtt_ms.push_back(static_cast<double>(now - sent_ns[id].load()) / 1e6);
  };
  op.read_loop();
  auto work1 = net::make_work_guard(observers_ioc);
  auto work2 = net::make_work_guard(operator_ioc);
  std::thread t_obs([&] { observers_ioc.run(); });
  std::thread t_op([&] { operator_ioc.run(); });

  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // settle
  const auto c0 = server.counters();
  std::vector<std::uint64_t> obs0;
  for (auto& o : observers) obs0.push_back(o->messages.load());
  const auto t0 = Clock::now();

  // Operator writes, on operator_ioc only: one async_write at a time, the send time taken just
  // before it starts.
  std::deque<std::pair<std::size_t, std::string>> outq;
  std::function<void()> write_front = [&] {
    sent_ns[outq.front().first] = Clock::now().time_since_epoch().count();
    op.ws.async_write(net::buffer(outq.front().second), [&](beast::error_code ec, std::size_t) {
      outq.pop_front();
      if (!ec && !outq.empty()) write_front();
    });
  };
  std::size_t i = 0;
  auto next = Clock::now();
  for (auto _ : state) {
    next += std::chrono::milliseconds(10);  // 100 Hz
    std::this_thread::sleep_until(next);
    const std::size_t id = i++;
    std::string msg = json{{"type", "joint_jog"}, {"deg_s", {1.5, -2.25, 0.5, 0, 0, 3.75}}, {"id", id}}.dump();
    net::post(operator_ioc, [&, id, msg = std::move(msg)]() mutable {
      outq.emplace_back(id, std::move(msg));
      if (outq.size() == 1) write_front();
    });
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // last replies
  const double secs = std::chrono::duration<double>(Clock::now() - t0).count();
  const auto c1 = server.counters();
  std::uint64_t obs_states = 0;
  for (std::size_t k = 0; k < observers.size(); ++k) obs_states += observers[k]->messages.load() - obs0[k];

  std::vector<double> rtt;
  {
    std::lock_guard lk(rtt_mu);
    rtt = rtt_ms;
  }
  state.counters["rtt_p50_ms"] = percentile(rtt, 0.50);
  state.counters["rtt_p99_ms"] = percentile(rtt, 0.99);
  state.counters["server_p50_ms"] = c1.reply_p50_ms;
  state.counters["server_p99_ms"] = c1.reply_p99_ms;
  state.counters["server_max_ms"] = c1.reply_max_ms;
  state.counters["replies"] = static_cast<double>(rtt.size());
  state.counters["observer_states_hz"] = static_cast<double>(obs_states) / kObservers / secs;
  state.counters["states_skipped"] = static_cast<double>(c1.states_skipped - c0.states_skipped);
  state.counters["state_bytes"] = static_cast<double>(state_bytes);

  server.stop();
  work1.reset();
  work2.reset();
  observers_ioc.stop();
  operator_ioc.stop();
  t_obs.join();
  t_op.join();
}

}  // namespace

BENCHMARK(BM_Observers50Operator)->Name("server/observers50_operator_p99")->Iterations(500)->UseRealTime()->Unit(benchmark::kMillisecond);
