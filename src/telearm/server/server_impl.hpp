// server_impl.hpp — internal to src/telearm/server: WebServer::Impl, the state every server file
// shares (options, the io_context, the session registry and lease, the worker queue, counters),
// and its member declarations. Which file defines what:
//   http_util.cpp     the text helpers (namespace detail, http_util.hpp)
//   ws_session.cpp    WsSession: one WebSocket client, incl. the e-stop fast path (on_estop)
//   http_session.cpp  HttpSession: one HTTP connection (files, /api/welcome, token, upgrade, 413/431),
//                     Impl::resolve_static (the static roots), the Host check (Impl::header_refusal)
//   lease.cpp         the session registry and the control lease (take/release/lose/broadcast, check timer)
//   dispatch.cpp      the worker: the queue, per-client parking, finish_job, the gate
//   web_server.cpp    start/stop, the accept loop and connection limits, the telemetry tick,
//                     stats_json, and the WebServer facade
//
// Layout: one io_context on two threads. The acceptor and the two timers (telemetry tick, lease
// check) live on the server strand; every connection lives on its own strand (the socket is
// accepted onto it). Shared state — the session registry and the lease — is under Impl::mu.
// An e-stop is handled on its connection's strand (WsSession::on_estop -> StationApi::estop_now);
// every other forwarded message goes through one worker thread (Impl::worker_loop) stamped with
// the e-stop epoch it arrived in, and its reply may come later from a station thread
// (Impl::finish_job). No shared_ptr<session> is ever released while Impl::mu is held (session
// destructors take it).
#pragma once

#include "telearm/api/replies.hpp"
#include "telearm/server/any_stream.hpp"
#include "telearm/server/camera_feed.hpp"
#include "telearm/server/http_util.hpp"
#include "telearm/server/web_server.hpp"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

namespace telearm::server {

namespace detail {

inline constexpr std::size_t kReadChunk = 16384;

class WsSession;
class HttpSession;
class CameraSession;

}  // namespace detail

struct WebServer::Impl {
  // The sessions (ws_session.hpp, http_session.hpp) by their short names.
  using WsSession = detail::WsSession;
  using HttpSession = detail::HttpSession;
  using CameraSession = detail::CameraSession;

  Impl(ServerOptions o, StationApi& s) : opt(std::move(o)), station(s), dof(s.dof()) {
    token = opt.token.empty() ? detail::random_token() : opt.token;
    opt.telemetry_hz = std::clamp(opt.telemetry_hz, 0.1, 1000.0);
    if (opt.max_send_queue == 0) opt.max_send_queue = 1;
    if (opt.max_pending_per_client == 0) opt.max_pending_per_client = 1;
    if (!opt.static_dir.empty()) roots.push_back({"/", fs::path(opt.static_dir)});
  }

  ServerOptions opt;
  StationApi& station;
  const int dof;  // what per-joint arrays are decoded against (api::decode)
  std::string token;

  // I/O
  std::optional<net::ssl::context> tls;  // options.tls: the server context every connection shares
  std::unique_ptr<net::io_context> ioc;
  std::optional<Strand> strand;
  std::optional<net::executor_work_guard<net::io_context::executor_type>> work;
  std::optional<tcp::acceptor> acceptor;
  std::optional<net::steady_timer> tick_timer, lease_timer;
  Clock::time_point next_tick;
  std::vector<std::thread> io_threads;
  std::mutex run_mu;
  std::condition_variable run_cv;
  int running_threads = 0;
  bool started = false;
  std::atomic<bool> stopping{false};
  bool stopped = false;

  unsigned short port = 0;
  std::string url_host;
  std::vector<std::string> allowed_origins;

  // Static roots
  struct Root {
    std::string prefix;
    fs::path dir;
  };
  mutable std::mutex roots_mu;
  std::vector<Root> roots;

  // Sessions and the lease (under mu)
  mutable std::mutex mu;
  std::map<std::uint64_t, std::weak_ptr<WsSession>> ws_sessions;
  std::map<std::uint64_t, std::weak_ptr<HttpSession>> http_sessions;
  std::uint64_t next_id = 1;
  std::uint64_t holder = 0;
  Clock::time_point holder_activity;

  // The camera relay (/camera, camera_session.cpp): set before start(), under mu.
  CameraFeed* camera = nullptr;
  std::map<std::uint64_t, std::weak_ptr<CameraSession>> camera_sessions;
  std::atomic<std::uint64_t> c_camera_frames{0};
  void add_camera(std::uint64_t id, const std::shared_ptr<CameraSession>& s) {
    std::lock_guard lk(mu);
    camera_sessions[id] = s;
  }
  void remove_camera(std::uint64_t id) {
    conn_release_ws(id);  // connection limits: the upgraded connection's slot
    std::lock_guard lk(mu);
    camera_sessions.erase(id);
  }
  std::vector<std::shared_ptr<CameraSession>> camera_snapshot() const {
    std::vector<std::shared_ptr<CameraSession>> v;
    std::lock_guard lk(mu);
    for (const auto& [id, w] : camera_sessions)
      if (auto s = w.lock()) v.push_back(std::move(s));
    return v;
  }

  // Telemetry (server strand only)
  std::optional<std::uint64_t> last_seq;
  std::uint64_t last_scene_version = 0;

  // Worker
  struct Job {
    bool lease_lost = false;
    std::shared_ptr<WsSession> session;  // keeps a paused session (no I/O pending) alive until its reply
    api::Message message;                // decoded on arrival (api::decode): only valid messages queue
    std::optional<json> id;
    Clock::time_point t_in;
    std::uint64_t epoch = 0;  // the station's e-stop epoch when the message arrived
  };
  std::mutex q_mu;
  std::condition_variable q_cv;
  std::deque<Job> queue;
  // A client whose reply is still outstanding (arm waiting for the device, `sessions` reading the
  // database) has its later messages parked here, so each client's messages still run in the
  // order it sent them, while other clients' run meanwhile. Under q_mu.
  std::map<std::uint64_t, std::deque<Job>> parked;  // by session id; present = a reply is outstanding
  // The jobs whose reply the station still owes, by ticket. The station's callbacks carry only
  // the ticket, never a session: a station thread must not hold (and so maybe destroy) a session
  // after stop() has taken the io_context away. stop() clears this before the io_context goes.
  std::map<std::uint64_t, Job> in_station;  // under q_mu
  std::uint64_t next_ticket = 0;            // under q_mu
  void finish_job(const Job& job, json r);

  // Callbacks from station threads (deferred replies, e-stop confirmations) post to sessions
  // only while the gate is open; stop() closes it before the io_context goes.
  struct Gate {
    std::mutex mu;
    bool open = true;
  };
  std::shared_ptr<Gate> gate = std::make_shared<Gate>();
  bool q_stop = false;
  std::thread worker;

  // Counters
  std::atomic<std::uint64_t> c_clients{0}, c_clients_total{0}, c_states_sent{0}, c_states_skipped{0},
      c_messages_in{0}, c_forwarded{0}, c_errors{0}, c_http{0}, c_estops{0};
  mutable std::mutex lat_mu;
  std::vector<double> lat_ring = std::vector<double>(4096, 0.0);
  std::size_t lat_count = 0, lat_next = 0;

  unsigned short start();
  void stop();
  void do_accept();
  void on_accept(beast::error_code ec, tcp::socket socket);
  void schedule_tick();
  void on_tick();
  void schedule_lease_check();
  void on_lease_check();

  std::uint64_t new_id() {
    std::lock_guard lk(mu);
    return next_id++;
  }
  void add_http(std::uint64_t id, const std::shared_ptr<HttpSession>& s) {
    std::lock_guard lk(mu);
    http_sessions[id] = s;
  }
  void remove_http(std::uint64_t id) {
    std::lock_guard lk(mu);
    http_sessions.erase(id);
  }
  void add_ws(std::uint64_t id, const std::shared_ptr<WsSession>& s) {
    {
      std::lock_guard lk(mu);
      ws_sessions[id] = s;
    }
    ++c_clients;
    ++c_clients_total;
  }
  void on_ws_closed(std::uint64_t id);
  void remove_ws_entry(std::uint64_t id) {
    conn_release_ws(id);  // connection limits
    std::lock_guard lk(mu);
    ws_sessions.erase(id);
  }
  std::vector<std::shared_ptr<WsSession>> ws_snapshot_locked() const;

  // Lease (all take mu)
  void note_activity(std::uint64_t id) {
    std::lock_guard lk(mu);
    if (holder == id) holder_activity = Clock::now();
  }
  bool is_holder(std::uint64_t id) const {
    std::lock_guard lk(mu);
    return holder == id;
  }
  std::uint64_t current_holder() const {
    std::lock_guard lk(mu);
    return holder;
  }
  /// 0 = taken (or already held), else the other holder.
  std::uint64_t lease_take(std::uint64_t id);
  /// true = released (or nobody held it), false = somebody else holds it.
  bool lease_release(std::uint64_t id);
  void lose_lease_locked(std::vector<std::shared_ptr<WsSession>>& keep);
  void broadcast_lease_locked(std::vector<std::shared_ptr<WsSession>>& keep);

  void enqueue(Job job) {
    {
      std::lock_guard lk(q_mu);
      if (q_stop) return;
      queue.push_back(std::move(job));  // e-stops never come here (WsSession::on_estop)
    }
    q_cv.notify_one();
  }
  void worker_loop();

  void record_latency(Clock::duration d) {
    std::lock_guard lk(lat_mu);
    lat_ring[lat_next] = std::chrono::duration<double, std::milli>(d).count();
    lat_next = (lat_next + 1) % lat_ring.size();
    lat_count = std::min(lat_count + 1, lat_ring.size());
  }

  /// The page's own origin (scheme://Host, the Host header already checked), or one of the
  /// station's addresses: a page served from elsewhere may not open /ws with the cookie.
  bool origin_allowed(std::string_view origin, std::string_view host) const {
    const std::string_view scheme = tls ? "https://" : "http://";
    if (!host.empty() && origin.size() == scheme.size() + host.size() && origin.substr(0, scheme.size()) == scheme &&
        origin.substr(scheme.size()) == host)
      return true;
    return std::find(allowed_origins.begin(), allowed_origins.end(), origin) != allowed_origins.end();
  }
  /// `refused` (if given) gets the 404 text when an extra root refuses the file type.
  std::optional<fs::path> resolve_static(const std::string& path, bool& is_root_page, std::string* refused = nullptr) const;
  json stats_json() const;
  // The station's welcome, typed; a station that throws or answers a non-object counts as an
  // error and yields a bare welcome rather than a dropped client.
  json station_welcome() {
    json w;
    try {
      w = station.welcome();
    } catch (const std::exception&) {
      ++c_errors;
    }
    if (!w.is_object()) w = json::object();
    w["type"] = "welcome";
    if (camera) {
      const CameraFeedStatus st = camera->status();
      w["camera"] = {{"url", "/camera"}, {"max_fps", st.max_fps}, {"width", st.max_width}, {"height", st.max_height}, {"source", st.source}};
    } else {
      w["camera"] = nullptr;
    }
    return w;
  }

  // --- Connection limits, accept back-off, Host check (docs/api.md "Access") ------------------
  // Every accepted socket holds one slot (in the total and for its client address) until it
  // closes: ~HttpSession releases it, or after the upgrade ~WsSession (through remove_ws_entry).
  // conn_mu is taken alone (never with mu held inside it). Defined in web_server.cpp (limits,
  // back-off) and http_session.cpp (the Host check).
  mutable std::mutex conn_mu;
  std::size_t conn_open = 0;
  std::size_t conn_refusing = 0;
  std::map<net::ip::address, std::size_t> conn_by_address;
  std::map<std::uint64_t, net::ip::address> conn_ws;  // upgraded connections, by WsSession id
  std::atomic<std::uint64_t> c_refused{0}, c_accept_errors{0}, c_timeouts{0}, c_tls_failures{0};
  std::optional<net::steady_timer> accept_timer;  // server strand
  std::chrono::milliseconds accept_backoff{0};
  net::ip::address listen_address;
  bool any_ip_host = false;  // listening on 0.0.0.0 or ::

  /// Empty = admitted (counted until conn_release), else why not (the 503 text).
  std::string conn_admit(const net::ip::address& a);
  void conn_release(const net::ip::address& a);
  void conn_adopt_ws(std::uint64_t ws_id, const net::ip::address& a);
  void conn_release_ws(std::uint64_t ws_id);
  bool conn_refusal_begin();  ///< false = kMaxRefusing refusals are already being written
  void conn_refusal_end();
  void on_accept_error(beast::error_code ec);
  void host_check_init(const net::ip::address& listen);
  std::string accepted_hosts() const;
  /// Empty = the Host header names this station; else the refusal text.
  std::string host_problem(std::string_view host) const;
  /// Duplicate Host/Origin, missing or wrong Host: the status and text to refuse with.
  std::optional<std::pair<http::status, std::string>> header_refusal(const http::request<http::string_body>& req) const;
  // ---------------------------------------------------------------------------------------------
};

}  // namespace telearm::server
