// web_server.cpp — Boost.Beast HTTP + WebSocket server for the station (see web_server.hpp):
// start/stop (the io_context and its two I/O threads, the worker thread, the orderly shutdown),
// the accept loop with its connection limits and back-off, the telemetry tick (state and scene
// push, server strand), stats_json, and the WebServer facade. Threads, strands and who owns what:
// server_impl.hpp (WebServer::Impl), which also lists which file holds which part of the server.
#include "telearm/server/web_server.hpp"

#include "telearm/server/camera_session.hpp"
#include "telearm/server/http_session.hpp"
#include "telearm/server/http_util.hpp"
#include "telearm/server/server_impl.hpp"
#include "telearm/server/ws_session.hpp"

#include <algorithm>
#include <chrono>
#include <exception>
#include <filesystem>
#include <iostream>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace telearm::server {

using namespace detail;  // the server's internal helpers and sessions (http_util.hpp, *_session.hpp)

namespace {

// ---------------------------------------------------------------------------------------------
// Access limits (docs/api.md "Access"): connection accounting (request sizes and times:
// http_session.cpp; the Host header and the file types of the extra static roots: http_util.hpp).

constexpr std::chrono::milliseconds kAcceptBackoffMin{50}, kAcceptBackoffMax{1000};
constexpr std::size_t kMaxRefusing = 16;  // 503s being written at once; beyond, a refused socket is cut

}  // namespace

// ---------------------------------------------------------------------------------------------
// Connection limits (see the block at the end of Impl; the Host check is in http_session.cpp)

std::string WebServer::Impl::conn_admit(const net::ip::address& a) {
  std::lock_guard lk(conn_mu);
  const std::size_t total = std::max<std::size_t>(1, opt.max_connections);
  const std::size_t per_address = std::max<std::size_t>(1, opt.max_connections_per_address);
  if (conn_open >= total) return "503 too many connections: " + std::to_string(total) + " open (max_connections); try again later\n";
  std::size_t& mine = conn_by_address[a];
  if (mine >= per_address)
    return "503 too many connections from " + a.to_string() + ": " + std::to_string(per_address) +
           " open (max_connections_per_address); try again later\n";
  ++mine;
  ++conn_open;
  return {};
}

void WebServer::Impl::conn_release(const net::ip::address& a) {
  std::lock_guard lk(conn_mu);
  if (conn_open > 0) --conn_open;
  const auto it = conn_by_address.find(a);
  if (it != conn_by_address.end() && --it->second == 0) conn_by_address.erase(it);
}

void WebServer::Impl::conn_adopt_ws(std::uint64_t ws_id, const net::ip::address& a) {
  std::lock_guard lk(conn_mu);
  conn_ws[ws_id] = a;
}

void WebServer::Impl::conn_release_ws(std::uint64_t ws_id) {
  std::optional<net::ip::address> a;
  {
    std::lock_guard lk(conn_mu);
    const auto it = conn_ws.find(ws_id);
    if (it == conn_ws.end()) return;
    a = it->second;
    conn_ws.erase(it);
  }
  conn_release(*a);
}

bool WebServer::Impl::conn_refusal_begin() {
  std::lock_guard lk(conn_mu);
  if (conn_refusing >= kMaxRefusing) return false;
  ++conn_refusing;
  return true;
}

void WebServer::Impl::conn_refusal_end() {
  std::lock_guard lk(conn_mu);
  if (conn_refusing > 0) --conn_refusing;
}


// ---------------------------------------------------------------------------------------------

json WebServer::Impl::stats_json() const {
  json j = {{"clients", c_clients.load()},         {"clients_total", c_clients_total.load()},
            {"states_sent", c_states_sent.load()}, {"states_skipped", c_states_skipped.load()},
            {"messages_in", c_messages_in.load()}, {"messages_forwarded", c_forwarded.load()},
            {"errors", c_errors.load()},           {"http_requests", c_http.load()},
            {"estops", c_estops.load()},           {"tls", tls.has_value()},
            {"tls_failures", c_tls_failures.load()},
            {"telemetry_hz", opt.telemetry_hz},    {"lease_holder", current_holder() ? json(current_holder()) : json(nullptr)}};
  return j;
}

unsigned short WebServer::Impl::start() {
  if (started) throw std::logic_error("WebServer::start() called twice");
  started = true;
  if (opt.tls) {
    tls.emplace(net::ssl::context::tls_server);
    tls->set_options(net::ssl::context::default_workarounds | net::ssl::context::no_sslv2 | net::ssl::context::no_sslv3 |
                     net::ssl::context::no_tlsv1 | net::ssl::context::no_tlsv1_1 | net::ssl::context::single_dh_use);
    beast::error_code tec;
    tls->use_certificate_chain_file(opt.tls_cert_file, tec);
    if (tec) throw std::runtime_error("TLS: cannot use the certificate '" + opt.tls_cert_file + "': " + tec.message());
    tls->use_private_key_file(opt.tls_key_file, net::ssl::context::pem, tec);
    if (tec) throw std::runtime_error("TLS: cannot use the private key '" + opt.tls_key_file + "': " + tec.message());
  }
  ioc = std::make_unique<net::io_context>(2);
  strand.emplace(net::make_strand(*ioc));

  beast::error_code ec;
  net::ip::address addr;
  if (opt.listen == "localhost")
    addr = net::ip::make_address("127.0.0.1");
  else
    addr = net::ip::make_address(opt.listen, ec);
  if (ec) throw std::runtime_error("cannot listen on '" + opt.listen + "': not an IP address");
  acceptor.emplace(*strand);
  const tcp::endpoint ep(addr, opt.port);
  acceptor->open(ep.protocol(), ec);
  if (!ec) acceptor->set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) acceptor->bind(ep, ec);
  if (!ec) acceptor->listen(net::socket_base::max_listen_connections, ec);
  if (ec) {
    acceptor.reset();
    throw std::runtime_error("cannot listen on " + opt.listen + ":" + std::to_string(opt.port) + ": " + ec.message());
  }
  port = acceptor->local_endpoint().port();

  std::string host;
  if (opt.listen == "localhost")
    host = "localhost";
  else if (addr.is_unspecified())
    host = "127.0.0.1";
  else if (addr.is_v6())
    host = "[" + addr.to_string() + "]";
  else
    host = addr.to_string();
  url_host = host;
  const std::string p = ":" + std::to_string(port);
  const std::string scheme = tls ? "https://" : "http://";
  allowed_origins = {scheme + "127.0.0.1" + p, scheme + "localhost" + p, scheme + host + p};
  if (addr.is_v6()) allowed_origins.push_back(scheme + "[::1]" + p);
  host_check_init(addr);

  try {
    last_scene_version = station.scene_version();
  } catch (const std::exception&) {
    ++c_errors;
  }
  worker = std::thread([this] { worker_loop(); });
  work.emplace(net::make_work_guard(*ioc));
  tick_timer.emplace(*strand);
  lease_timer.emplace(*strand);
  net::post(*strand, [this] {
    do_accept();
    next_tick = Clock::now();
    schedule_tick();
    schedule_lease_check();
  });
  running_threads = 2;
  for (int i = 0; i < 2; ++i)
    io_threads.emplace_back([this] {
      for (;;) {
        try {
          ioc->run();
          break;
        } catch (const std::exception& e) {
          ++c_errors;
          std::cerr << "telearm server: " << e.what() << "\n";
        }
      }
      std::lock_guard lk(run_mu);
      --running_threads;
      run_cv.notify_all();
    });
  return port;
}

void WebServer::Impl::do_accept() {
  if (stopping) return;
  acceptor->async_accept(net::make_strand(*ioc), [this](beast::error_code ec, tcp::socket s) { on_accept(ec, std::move(s)); });
}

void WebServer::Impl::on_accept(beast::error_code ec, tcp::socket socket) {
  if (ec == net::error::operation_aborted || stopping) return;
  if (ec) return on_accept_error(ec);
  accept_backoff = std::chrono::milliseconds(0);
  beast::error_code ignore;
  const tcp::endpoint remote = socket.remote_endpoint(ignore);
  if (!ignore) {  // else the peer is gone already
    socket.set_option(tcp::no_delay(true), ignore);
    const net::ip::address who = client_address(remote.address());
    std::string refusal = conn_admit(who);
    if (refusal.empty()) {
      auto s = std::make_shared<HttpSession>(*this, std::move(socket), tls ? &*tls : nullptr, new_id());
      s->hold_slot(who);
      s->run();
    } else {
      ++c_refused;
      if (conn_refusal_begin()) {
        std::make_shared<HttpSession>(*this, std::move(socket), tls ? &*tls : nullptr, new_id())->run_refused(std::move(refusal));
      } else {
        ++c_errors;
        socket.close(ignore);
      }
    }
  }
  do_accept();
}

// EMFILE/ENFILE leave the connection in the backlog, so accepting again at once fails at once
// (a core spinning while nothing is served): wait 50 ms, doubling to 1 s, until an accept works.
void WebServer::Impl::on_accept_error(beast::error_code ec) {
  ++c_errors;
  ++c_accept_errors;
  const bool first = accept_backoff.count() == 0;
  accept_backoff = std::clamp(accept_backoff * 2, kAcceptBackoffMin, kAcceptBackoffMax);
  if (first) std::cerr << "telearm server: accept failed (" << ec.message() << "); retrying with a back-off up to 1 s\n";
  if (!accept_timer) accept_timer.emplace(*strand);
  accept_timer->expires_after(accept_backoff);
  accept_timer->async_wait([this](beast::error_code e) {
    if (!e) do_accept();
  });
}

void WebServer::Impl::schedule_tick() {
  if (stopping) return;
  const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / opt.telemetry_hz));
  next_tick += period;
  const auto now = Clock::now();
  if (next_tick < now) next_tick = now + period;  // fell behind: do not burst
  tick_timer->expires_at(next_tick);
  tick_timer->async_wait([this](beast::error_code ec) {
    if (!ec) on_tick();
  });
}

void WebServer::Impl::on_tick() {
  if (stopping) return;
  try {
    const std::uint64_t seq = station.state_seq();
    if (!last_seq || *last_seq != seq) {
      last_seq = seq;
      json st = station.state();
      if (st.is_object()) {
        st.erase("lease");
        if (!st.contains("type")) st["type"] = "state";
        std::string base = to_text(st);  // "{...}" with at least "type": splice the per-client lease in
        base.pop_back();
        std::vector<std::shared_ptr<WsSession>> sessions;
        std::uint64_t h = 0;
        {
          std::lock_guard lk(mu);
          sessions = ws_snapshot_locked();
          h = holder;
        }
        base += ",\"lease\":{\"holder\":" + (h ? std::to_string(h) : std::string("null")) + ",\"you\":";
        const auto others = std::make_shared<const std::string>(base + "false}}");
        const auto mine = h ? std::make_shared<const std::string>(base + "true}}") : others;
        for (const auto& s : sessions) s->post_state(s->id() == h ? mine : others);
      }
    }
    const std::uint64_t sv = station.scene_version();
    if (sv != last_scene_version) {
      last_scene_version = sv;
      const auto text = std::make_shared<const std::string>(to_text(api::encode(api::ScenePush{station.scene()})));
      std::vector<std::shared_ptr<WsSession>> sessions;
      {
        std::lock_guard lk(mu);
        sessions = ws_snapshot_locked();
      }
      for (const auto& s : sessions) s->post_control(text);
    }
  } catch (const std::exception&) {
    ++c_errors;
  }
  schedule_tick();
}

void WebServer::Impl::stop() {
  if (!started || stopped) return;
  stopped = true;
  stopping = true;
  net::post(*strand, [this] {
    beast::error_code ec;
    acceptor->close(ec);
    if (accept_timer) accept_timer->cancel();
    tick_timer->cancel();
    lease_timer->cancel();
  });
  {
    std::vector<std::shared_ptr<WsSession>> ws;
    std::vector<std::shared_ptr<HttpSession>> hs;
    {
      std::lock_guard lk(mu);
      ws = ws_snapshot_locked();
      for (const auto& [id, w] : http_sessions)
        if (auto s = w.lock()) hs.push_back(std::move(s));
    }
    for (const auto& s : ws) s->post_close(websocket::close_code::going_away, "server stopping");
    for (const auto& s : camera_snapshot()) s->post_close();
    for (const auto& s : hs) s->post_close();
  }
  work.reset();
  {
    std::unique_lock lk(run_mu);
    run_cv.wait_for(lk, std::chrono::seconds(1), [&] { return running_threads == 0; });
  }
  ioc->stop();
  for (auto& t : io_threads) t.join();
  io_threads.clear();
  {
    std::lock_guard lk(q_mu);
    q_stop = true;
  }
  q_cv.notify_all();
  if (worker.joinable()) worker.join();
  {
    std::lock_guard lk(gate->mu);  // no station thread posts to a session from here on
    gate->open = false;
  }
  {
    std::lock_guard lk(q_mu);
    parked.clear();
    in_station.clear();  // replies still owed by the station go nowhere now
  }
  bool lost = false;
  {
    std::lock_guard lk(mu);
    lost = holder != 0;
    holder = 0;
  }
  if (lost) {
    try {
      station.on_lease_lost();
    } catch (const std::exception&) {
      ++c_errors;
    }
  }
  // Everything bound to the io_context goes before it; pending handlers (and the sessions they
  // own) are destroyed with it.
  acceptor.reset();
  accept_timer.reset();
  tick_timer.reset();
  lease_timer.reset();
  strand.reset();
  ioc.reset();
}

// ---------------------------------------------------------------------------------------------
// WebServer

WebServer::WebServer(ServerOptions options, StationApi& station) : impl_(std::make_unique<Impl>(std::move(options), station)) {}

WebServer::~WebServer() { stop(); }

unsigned short WebServer::start() { return impl_->start(); }

void WebServer::stop() { impl_->stop(); }

std::string WebServer::url() const {
  return (impl_->tls ? "https://" : "http://") + impl_->url_host + ":" + std::to_string(impl_->port) + "/?token=" + impl_->token;
}

unsigned short WebServer::port() const { return impl_->port; }

void WebServer::set_camera(CameraFeed* feed) {
  if (impl_->started) throw std::logic_error("WebServer::set_camera() after start()");
  impl_->camera = feed;
}

void WebServer::camera_frame_ready() {
  if (!impl_->started || impl_->stopping) return;
  for (const auto& s : impl_->camera_snapshot()) s->post_frame_ready();
}

const std::string& WebServer::token() const { return impl_->token; }

void WebServer::add_static_root(std::string url_prefix, std::string dir) {
  if (url_prefix.empty() || url_prefix.front() != '/') url_prefix.insert(url_prefix.begin(), '/');
  if (url_prefix.back() != '/') url_prefix.push_back('/');
  std::lock_guard lk(impl_->roots_mu);
  auto& roots = impl_->roots;
  roots.erase(std::remove_if(roots.begin(), roots.end(), [&](const Impl::Root& r) { return r.prefix == url_prefix; }), roots.end());
  roots.push_back({std::move(url_prefix), fs::path(std::move(dir))});
}

ServerCounters WebServer::counters() const {
  ServerCounters c;
  const Impl& i = *impl_;
  c.clients = i.c_clients;
  c.clients_total = i.c_clients_total;
  c.states_sent = i.c_states_sent;
  c.states_skipped = i.c_states_skipped;
  c.messages_in = i.c_messages_in;
  c.messages_forwarded = i.c_forwarded;
  c.errors = i.c_errors;
  c.http_requests = i.c_http;
  {
    std::lock_guard lk(i.conn_mu);
    c.connections = i.conn_open;
  }
  c.connections_refused = i.c_refused;
  c.accept_errors = i.c_accept_errors;
  c.tls_failures = i.c_tls_failures;
  c.camera_frames = i.c_camera_frames;
  c.timeouts = i.c_timeouts;
  std::vector<double> v;
  {
    std::lock_guard lk(i.lat_mu);
    v.assign(i.lat_ring.begin(), i.lat_ring.begin() + static_cast<std::ptrdiff_t>(i.lat_count));
  }
  if (!v.empty()) {
    std::sort(v.begin(), v.end());
    auto at = [&](double q) { return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))]; };
    c.reply_p50_ms = at(0.50);
    c.reply_p99_ms = at(0.99);
    c.reply_max_ms = v.back();
  }
  return c;
}

}  // namespace telearm::server
