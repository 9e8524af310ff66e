// bench_remote.cpp — what remote operation costs the server (issue 16), plain and TLS in one run:
//   server/connect_{ws,wss}        connect + (TLS handshake) + WebSocket upgrade + first message,
//                                  per connection, wall time (the client in this process)
//   server/state_push_{ws,wss}     10 clients receive ~3 KB states at 200 Hz for 2 s: the server
//                                  process's CPU per state written (the clients run in a child
//                                  process, so their decryption is not counted)
//   server/camera_relay_{1,10}     a 640x480 JPEG (ffmpeg's testsrc2, ~40 KB) published at 30 fps
//                                  to 1 and 10 camera pages that acknowledge every frame: the
//                                  server's CPU per second and the frames written per page
// The station is the tests' FakeStationApi (tests/support), so only the server is measured.
#include <benchmark/benchmark.h>

#include <boost/asio.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket.hpp>
#include <boost/beast/websocket/ssl.hpp>

#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <sstream>
#include <thread>
#include <vector>

#include "fake_station_api.hpp"
#include "telearm/server/camera_feed.hpp"
#include "telearm/server/tls.hpp"
#include "telearm/server/web_server.hpp"

namespace {

namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;
namespace ssl = net::ssl;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

double cpu_s() {
  rusage r{};
  getrusage(RUSAGE_SELF, &r);
  return static_cast<double>(r.ru_utime.tv_sec + r.ru_stime.tv_sec) + static_cast<double>(r.ru_utime.tv_usec + r.ru_stime.tv_usec) / 1e6;
}

const telearm::server::TlsIdentity& identity() {
  static const telearm::server::TlsIdentity id = [] {
    const fs::path d = fs::temp_directory_path() / ("telearm_bench_tls_" + std::to_string(::getpid()));
    fs::remove_all(d);
    return telearm::server::ensure_self_signed(d.string(), {});
  }();
  return id;
}

struct Server {
  Server(bool tls, double telemetry_hz, telearm::server::CameraFeed* camera = nullptr) : station(options()) {
    telearm::server::ServerOptions o;
    o.port = 0;
    o.telemetry_hz = telemetry_hz;
    o.tls = tls;
    if (tls) {
      o.tls_cert_file = identity().cert_file;
      o.tls_key_file = identity().key_file;
    }
    server = std::make_unique<telearm::server::WebServer>(o, station);
    if (camera) server->set_camera(camera);
    port = server->start();
  }
  static telearm::testing::FakeStationApi::Options options() {
    telearm::testing::FakeStationApi::Options so;
    so.realistic_state = true;
    return so;
  }
  telearm::testing::FakeStationApi station;
  std::unique_ptr<telearm::server::WebServer> server;
  unsigned short port = 0;
};

// A WebSocket client over plain TCP or TLS (trusting the bench's certificate).
struct Client {
  Client(net::io_context& ioc, ssl::context* tls) {
    if (tls)
      wss = std::make_unique<websocket::stream<beast::ssl_stream<beast::tcp_stream>>>(ioc, *tls);
    else
      ws = std::make_unique<websocket::stream<beast::tcp_stream>>(ioc);
  }
  void open(unsigned short port, const std::string& target) {
    const tcp::endpoint ep(net::ip::make_address("127.0.0.1"), port);
    const std::string host = "127.0.0.1:" + std::to_string(port);
    if (wss) {
      beast::get_lowest_layer(*wss).connect(ep);
      wss->next_layer().handshake(ssl::stream_base::client);
      wss->handshake(host, target);
    } else {
      beast::get_lowest_layer(*ws).connect(ep);
      ws->handshake(host, target);
    }
  }
  template <class F>
  void with(F f) {
    if (wss)
      f(*wss);
    else
      f(*ws);
  }
  std::unique_ptr<websocket::stream<beast::tcp_stream>> ws;
  std::unique_ptr<websocket::stream<beast::ssl_stream<beast::tcp_stream>>> wss;
  beast::flat_buffer buf;
};

std::unique_ptr<ssl::context> client_tls(bool tls) {
  if (!tls) return nullptr;
  auto ctx = std::make_unique<ssl::context>(ssl::context::tls_client);
  ctx->load_verify_file(identity().cert_file);
  ctx->set_verify_mode(ssl::verify_peer);
  return ctx;
}

// `n` clients in a child process reading (and, on /camera, acknowledging every frame) until killed.
pid_t spawn_clients(bool tls, unsigned short port, const std::string& target, int n, bool ack) {
  int ready[2];
  if (pipe(ready) != 0) return -1;
  const pid_t pid = fork();
  if (pid == 0) {
    close(ready[0]);
    net::io_context ioc;
    auto ctx = client_tls(tls);
    std::vector<std::unique_ptr<Client>> cs;
    std::function<void(Client&)> read_loop = [&](Client& c) {
      c.with([&](auto& s) {
        s.async_read(c.buf, [&, cp = &c, sp = &s](beast::error_code ec, std::size_t) {
          if (ec) return;
          const bool frame = sp->got_binary();
          std::uint64_t seq = 0;
          if (frame) {
            const std::string b = beast::buffers_to_string(cp->buf.data());
            const std::uint32_t h = (std::uint32_t(std::uint8_t(b[0])) << 24) | (std::uint32_t(std::uint8_t(b[1])) << 16) |
                                    (std::uint32_t(std::uint8_t(b[2])) << 8) | std::uint32_t(std::uint8_t(b[3]));
            seq = nlohmann::json::parse(b.substr(4, h)).value("seq", 0ULL);
          }
          cp->buf.consume(cp->buf.size());
          if (frame && ack) {
            sp->text(true);
            sp->write(net::buffer(nlohmann::json({{"ack", seq}}).dump()));
          }
          read_loop(*cp);
        });
      });
    };
    try {
      for (int i = 0; i < n; ++i) {
        cs.push_back(std::make_unique<Client>(ioc, ctx.get()));
        cs.back()->open(port, target);
        read_loop(*cs.back());
      }
    } catch (...) {
      _exit(3);
    }
    const char ok = 1;
    if (write(ready[1], &ok, 1) != 1) _exit(4);
    ioc.run();
    _exit(0);
  }
  close(ready[1]);
  char c = 0;
  const bool up = read(ready[0], &c, 1) == 1;
  close(ready[0]);
  if (!up) {
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
    return -1;
  }
  return pid;
}

void stop_clients(pid_t pid) {
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
}

void BM_Connect(benchmark::State& state, bool tls) {
  Server s(tls, 50);
  auto ctx = client_tls(tls);
  const std::string target = "/ws?token=" + s.server->token();
  for (auto _ : state) {
    net::io_context ioc;
    Client c(ioc, ctx.get());
    c.open(s.port, target);
    c.with([&](auto& ws) { ws.read(c.buf); });  // the welcome
    c.with([&](auto& ws) { beast::get_lowest_layer(ws).close(); });
  }
}

void BM_StatePush(benchmark::State& state, bool tls) {
  constexpr int kClients = 10;
  Server s(tls, 200);
  const pid_t pid = spawn_clients(tls, s.port, "/ws?token=" + s.server->token(), kClients, false);
  if (pid < 0) return state.SkipWithError("the clients did not connect");
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  double cpu = 0, states = 0, wall = 0;
  for (auto _ : state) {
    const auto c0 = s.server->counters();
    const double u0 = cpu_s();
    const auto t0 = Clock::now();
    std::this_thread::sleep_for(std::chrono::seconds(2));
    wall += std::chrono::duration<double>(Clock::now() - t0).count();
    cpu += cpu_s() - u0;
    states += static_cast<double>(s.server->counters().states_sent - c0.states_sent);
  }
  stop_clients(pid);
  state.counters["server_cpu_us_per_state"] = states > 0 ? cpu / states * 1e6 : 0;
  state.counters["server_cpu_pct"] = 100 * cpu / wall;
  state.counters["states_per_s"] = states / wall;
}

// A feed that publishes one real JPEG at 30 fps from its own thread, as the capture would.
class StillFeed : public telearm::server::CameraFeed {
 public:
  explicit StillFeed(std::shared_ptr<const std::string> jpeg) : jpeg_(std::move(jpeg)) {}
  telearm::server::CameraFeedFrame latest() override {
    std::lock_guard lk(mu_);
    return frame_;
  }
  telearm::server::CameraFeedStatus status() override { return {"streaming", "", "bench", 30, 640, 480}; }
  void publish() {
    std::lock_guard lk(mu_);
    ++frame_.seq;
    frame_.captured = Clock::now();
    frame_.width = 640;
    frame_.height = 480;
    frame_.jpeg = jpeg_;
  }

 private:
  std::mutex mu_;
  telearm::server::CameraFeedFrame frame_;
  std::shared_ptr<const std::string> jpeg_;
};

std::shared_ptr<const std::string> test_jpeg() {
  const fs::path f = fs::temp_directory_path() / ("telearm_bench_" + std::to_string(::getpid()) + ".jpg");
  const std::string cmd = "ffmpeg -loglevel error -y -f lavfi -i testsrc2=size=640x480:rate=30 -frames:v 1 -q:v 5 " + f.string();
  if (std::system(cmd.c_str()) != 0) return nullptr;
  std::ifstream in(f, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  fs::remove(f);
  return std::make_shared<const std::string>(ss.str());
}

void BM_CameraRelay(benchmark::State& state, int pages) {
  auto jpeg = test_jpeg();
  if (!jpeg || jpeg->empty()) return state.SkipWithError("ffmpeg could not make the test JPEG");
  StillFeed feed(jpeg);
  Server s(false, 50, &feed);
  const pid_t pid = spawn_clients(false, s.port, "/camera?token=" + s.server->token(), pages, true);
  if (pid < 0) return state.SkipWithError("the pages did not connect");
  double cpu = 0, frames = 0, wall = 0;
  for (auto _ : state) {
    const auto c0 = s.server->counters();
    const double u0 = cpu_s();
    const auto t0 = Clock::now();
    auto next = t0;
    while (Clock::now() - t0 < std::chrono::seconds(2)) {
      next += std::chrono::microseconds(33333);
      std::this_thread::sleep_until(next);
      feed.publish();
      s.server->camera_frame_ready();
    }
    wall += std::chrono::duration<double>(Clock::now() - t0).count();
    cpu += cpu_s() - u0;
    frames += static_cast<double>(s.server->counters().camera_frames - c0.camera_frames);
  }
  stop_clients(pid);
  state.counters["server_cpu_pct"] = 100 * cpu / wall;
  state.counters["frames_per_s_per_page"] = frames / wall / pages;
  state.counters["jpeg_bytes"] = static_cast<double>(jpeg->size());
}

}  // namespace

BENCHMARK_CAPTURE(BM_Connect, ws, false)->Name("server/connect_ws")->Iterations(200)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Connect, wss, true)->Name("server/connect_wss")->Iterations(200)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_StatePush, ws, false)->Name("server/state_push_ws")->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_StatePush, wss, true)->Name("server/state_push_wss")->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_CameraRelay, one, 1)->Name("server/camera_relay_1")->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_CameraRelay, ten, 10)->Name("server/camera_relay_10")->Iterations(1)->UseRealTime()->Unit(benchmark::kMillisecond);
