// web_server.cpp — Boost.Beast HTTP + WebSocket server for the station (see web_server.hpp).
// Threads, strands and who owns what: server_impl.hpp (WebServer::Impl), which also lists which
// file holds which part of the server.
#include "telearm/server/web_server.hpp"

#include "telearm/server/http_util.hpp"
#include "telearm/server/server_impl.hpp"
#include "telearm/server/ws_session.hpp"

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <stdexcept>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

namespace telearm::server {

using namespace detail;  // NOLINT(google-build-using-namespace): the server's own helpers

namespace {

constexpr std::string_view kCookieName = "telearm_token";

// ---------------------------------------------------------------------------------------------
// Access limits (docs/api.md "Access"): connection accounting and request sizes (the Host header
// and the file types of the extra static roots: http_util.hpp).

constexpr std::chrono::milliseconds kAcceptBackoffMin{50}, kAcceptBackoffMax{1000};
constexpr std::size_t kMaxRefusing = 16;  // 503s being written at once; beyond, a refused socket is cut
constexpr std::chrono::seconds kWriteTimeout{60};  // one response (a large mesh to a slow client)
// Closing a socket with unread input sends a TCP reset, which can destroy the response still in
// the client's buffer (a 413 while it is sending its body): after the last response the server
// stops sending and reads what comes for at most this long / this much.
constexpr std::chrono::seconds kLingerTime{1};
constexpr std::size_t kLingerBytes = 1U << 20U;
constexpr std::size_t kHeaderLimitBytes = 16 * 1024, kBodyLimitBytes = 16 * 1024;

// ---------------------------------------------------------------------------------------------

const char* kNotBuiltPage =
    "<!doctype html><html><head><meta charset=\"utf-8\"><title>telearm</title></head><body>"
    "<h1>telearm</h1><p>The station is running, but the web UI is not built (no static directory "
    "was given). The WebSocket API is at <code>/ws</code> (docs/api.md); <code>/api/welcome</code> "
    "shows the station.</p></body></html>";

}  // namespace

namespace detail {

// ---------------------------------------------------------------------------------------------
// HTTP session (static files, /api/*, and the WebSocket upgrade hand-over)
class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(WebServer::Impl& srv, tcp::socket&& socket, std::uint64_t id)
      : srv_(srv), stream_(std::move(socket)), id_(id) {}
  ~HttpSession() {
    if (slot_) srv_.conn_release(*slot_);
    if (refusing_) srv_.conn_refusal_end();
    srv_.remove_http(id_);
  }

  /// The connection-limit slot (conn_admit) this connection holds until it closes.
  void hold_slot(net::ip::address a) { slot_ = std::move(a); }

  void run() {
    srv_.add_http(id_, shared_from_this());
    net::dispatch(stream_.get_executor(), beast::bind_front_handler(&HttpSession::do_read, shared_from_this()));
  }
  /// Over a connection limit (conn_refusal_begin done): 503 without reading a request, then close.
  void run_refused(std::string text) {
    refusing_ = true;
    srv_.add_http(id_, shared_from_this());
    net::dispatch(stream_.get_executor(), [self = shared_from_this(), text = std::move(text)]() mutable {
      self->reply_and_close(http::status::service_unavailable, std::move(text));
    });
  }
  void post_close() {
    net::post(stream_.get_executor(), [self = shared_from_this()] { self->stream_.close(); });
  }

 private:
  void do_read() {
    if (srv_.stopping) return stream_.close();
    parser_.emplace();
    parser_->header_limit(kHeaderLimitBytes);
    parser_->body_limit(kBodyLimitBytes);
    // The whole request within header_timeout, counted from the connection or the last response:
    // an idle or slowly dribbling connection (authenticated or not) holds its slot no longer.
    stream_.expires_after(std::max(srv_.opt.header_timeout, std::chrono::milliseconds(1)));
    http::async_read(stream_, buf_, *parser_, beast::bind_front_handler(&HttpSession::on_read, shared_from_this()));
  }

  void on_read(beast::error_code ec, std::size_t) {
    if (ec == http::error::end_of_stream) {
      stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
      return;
    }
    if (ec == beast::error::timeout) {
      ++srv_.c_timeouts;  // the stream has closed the socket
      return;
    }
    // Answered rather than reset, so the client sees why (then closed: the rest of the request is
    // not read as a next one).
    if (ec == http::error::body_limit)
      return reply_and_close(http::status::payload_too_large,
                             "413 request body larger than " + std::to_string(kBodyLimitBytes) + " bytes\n");
    if (ec == http::error::header_limit)
      return reply_and_close(http::status::request_header_fields_too_large,
                             "431 request header larger than " + std::to_string(kHeaderLimitBytes) + " bytes\n");
    if (ec && ec.category() == http::make_error_code(http::error::bad_target).category() && ec != http::error::partial_message)
      return reply_and_close(http::status::bad_request, "400 malformed HTTP request: " + ec.message() + "\n");
    if (ec) return;
    ++srv_.c_http;
    handle(parser_->release());
  }

  // A plain-text error with `Connection: close`, for when there is no usable request.
  void reply_and_close(http::status status, std::string text) {
    ++srv_.c_errors;
    set_cookie_ = false;
    http::response<http::string_body> res{status, 11};
    finish_headers(res, 11, false);
    res.set(http::field::content_type, "text/plain; charset=utf-8");
    res.set(http::field::cache_control, "no-store");
    if (status == http::status::service_unavailable) res.set(http::field::retry_after, "1");
    res.body() = std::move(text);
    res.prepare_payload();
    send(std::move(res));
  }

  // After the last response: stop sending, then read and discard what still comes (an oversized
  // body, a pipelined request) until the client closes, for at most kLingerTime / kLingerBytes.
  void linger() {
    beast::error_code ec;
    stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
    if (ec) return;  // ~HttpSession closes the socket
    buf_.clear();
    lingered_ = 0;
    stream_.expires_after(kLingerTime);
    do_drain();
  }
  void do_drain() {
    stream_.async_read_some(buf_.prepare(kReadChunk), [self = shared_from_this()](beast::error_code ec, std::size_t n) {
      self->lingered_ += n;
      if (ec || self->lingered_ > kLingerBytes) return;  // closed, timed out, or too much: ~HttpSession closes
      self->do_drain();
    });
  }

  template <class Body>
  void finish_headers(http::response<Body>& res, unsigned version, bool keep_alive) {
    res.version(version);
    res.keep_alive(keep_alive);
    res.set(http::field::server, "telearm");
    res.set("X-Content-Type-Options", "nosniff");
    res.set("Referrer-Policy", "no-referrer");  // the token is in the page URL
    res.set(http::field::cache_control, "no-cache");
    if (set_cookie_)
      res.set(http::field::set_cookie, std::string(kCookieName) + "=" + srv_.token + "; Path=/; HttpOnly; SameSite=Strict");
  }

  template <class Body>
  void send(http::response<Body>&& res) {
    auto sp = std::make_shared<http::response<Body>>(std::move(res));
    const bool close = sp->need_eof();
    stream_.expires_after(kWriteTimeout);
    http::async_write(stream_, *sp, [self = shared_from_this(), sp, close](beast::error_code ec, std::size_t) {
      if (ec) return;
      if (close) return self->linger();
      self->do_read();
    });
  }

  void send_text(const http::request<http::string_body>& req, http::status status, std::string body,
                 const char* content_type = "text/plain; charset=utf-8") {
    http::response<http::string_body> res{status, req.version()};
    finish_headers(res, req.version(), req.keep_alive());
    res.set(http::field::content_type, content_type);
    if (status == http::status::unauthorized || status == http::status::forbidden || status == http::status::not_found)
      res.set(http::field::cache_control, "no-store");
    if (req.method() == http::verb::head) {
      res.content_length(body.size());
    } else {
      res.body() = std::move(body);
      res.prepare_payload();
    }
    send(std::move(res));
  }

  void handle(http::request<http::string_body> req) {
    set_cookie_ = false;
    // Host and Origin headers (DNS rebinding, ambiguous duplicates): before the token, for plain
    // requests and the upgrade alike.
    if (auto why = srv_.header_refusal(req)) return refuse(req, why->first, std::move(why->second));
    const std::string_view target = sv(req.target());
    const auto qpos = target.find('?');
    const std::string_view raw_path = target.substr(0, qpos);
    const std::string_view query = qpos == std::string_view::npos ? std::string_view{} : target.substr(qpos + 1);

    // Access: the token in the query, or the cookie set on an authenticated load.
    bool by_query = false, by_cookie = false, any_token = false;
    if (const auto q = query_param(query, "token")) {
      any_token = true;
      by_query = constant_time_equal(*q, srv_.token);
    }
    for (auto [it, end] = req.equal_range(http::field::cookie); it != end; ++it)
      for (const auto v : cookie_values(sv(it->value()), kCookieName)) {
        any_token = true;
        by_cookie = constant_time_equal(v, srv_.token) || by_cookie;
      }
    const bool authed = by_query || by_cookie;
    const auto path = percent_decode(raw_path, false);

    if (websocket::is_upgrade(req)) {
      if (!path || *path != "/ws") return refuse(req, http::status::not_found, "404 not found\n");
      if (!authed)
        return refuse(req, http::status::unauthorized,
                      any_token ? "401 wrong token\n" : "401 missing token: connect to /ws?token=TOKEN (printed by telearm run)\n");
      const auto origin = req.find(http::field::origin);
      if (origin != req.end() && !srv_.origin_allowed(sv(origin->value())))
        return refuse(req, http::status::forbidden, "403 foreign Origin: " + std::string(sv(origin->value())) + "\n");
      stream_.expires_never();
      const std::uint64_t ws_id = srv_.new_id();
      auto ws = std::make_shared<WsSession>(srv_, stream_.release_socket(), ws_id);
      if (slot_) srv_.conn_adopt_ws(ws_id, *slot_);  // the connection keeps its slot as a WebSocket
      slot_.reset();
      ws->run(std::move(req));
      return;
    }
    if (!authed)
      return refuse(req, http::status::unauthorized,
                    any_token ? "401 wrong token\n" : "401 missing token: open the URL that telearm run printed (http://HOST:PORT/?token=TOKEN)\n");
    set_cookie_ = by_query;
    if (req.method() != http::verb::get && req.method() != http::verb::head)
      return send_text(req, http::status::method_not_allowed, "405 only GET and HEAD\n");
    if (!path) return send_text(req, http::status::bad_request, "400 bad path\n");
    if (*path == "/ws") return send_text(req, http::status::bad_request, "400 /ws needs a WebSocket upgrade\n");
    if (*path == "/api/welcome") {
      json w = srv_.station_welcome();
      w["server"] = srv_.stats_json();
      return send_text(req, http::status::ok, to_text(w) + "\n", "application/json");
    }
    bool root_page = false;
    std::string type_refused;
    const auto file = srv_.resolve_static(*path, root_page, &type_refused);
    if (!file) {
      if (root_page) return send_text(req, http::status::ok, kNotBuiltPage, "text/html; charset=utf-8");
      return send_text(req, http::status::not_found, type_refused.empty() ? std::string("404 not found\n") : type_refused);
    }
    beast::error_code ec;
    http::file_body::value_type body;
    body.open(file->c_str(), beast::file_mode::scan, ec);
    if (ec) return send_text(req, http::status::not_found, "404 not found\n");
    const auto size = body.size();
    if (req.method() == http::verb::head) {
      http::response<http::empty_body> res{http::status::ok, req.version()};
      finish_headers(res, req.version(), req.keep_alive());
      res.set(http::field::content_type, mime_type(*file));
      res.content_length(size);
      return send(std::move(res));
    }
    http::response<http::file_body> res{std::piecewise_construct, std::make_tuple(std::move(body)),
                                        std::make_tuple(http::status::ok, req.version())};
    finish_headers(res, req.version(), req.keep_alive());
    res.set(http::field::content_type, mime_type(*file));
    res.content_length(size);
    send(std::move(res));
  }

  void refuse(const http::request<http::string_body>& req, http::status status, std::string body) {
    ++srv_.c_errors;
    set_cookie_ = false;
    send_text(req, status, std::move(body));
  }

  WebServer::Impl& srv_;
  beast::tcp_stream stream_;
  const std::uint64_t id_;
  beast::flat_buffer buf_;
  std::optional<http::request_parser<http::string_body>> parser_;
  bool set_cookie_ = false;
  // connection limits
  std::optional<net::ip::address> slot_;
  bool refusing_ = false;
  std::size_t lingered_ = 0;
};

}  // namespace detail

// ---------------------------------------------------------------------------------------------
// Impl

std::vector<std::shared_ptr<WsSession>> WebServer::Impl::ws_snapshot_locked() const {
  std::vector<std::shared_ptr<WsSession>> out;
  out.reserve(ws_sessions.size());
  for (const auto& [id, w] : ws_sessions)
    if (auto s = w.lock()) out.push_back(std::move(s));
  return out;
}

void WebServer::Impl::broadcast_lease_locked(std::vector<std::shared_ptr<WsSession>>& keep) {
  json m = {{"type", "lease"}, {"holder", holder ? json(holder) : json(nullptr)}};
  auto text = std::make_shared<const std::string>(to_text(m));
  keep = ws_snapshot_locked();
  for (const auto& s : keep) s->post_control(text);  // posted under mu: every client sees changes in order
}

void WebServer::Impl::lose_lease_locked(std::vector<std::shared_ptr<WsSession>>& keep) {
  holder = 0;
  Job j;
  j.lease_lost = true;
  enqueue(std::move(j));
  broadcast_lease_locked(keep);
}

std::uint64_t WebServer::Impl::lease_take(std::uint64_t id) {
  std::vector<std::shared_ptr<WsSession>> keep;  // released after the lock
  std::lock_guard lk(mu);
  if (holder != 0 && holder != id) return holder;
  const bool changed = holder != id;
  holder = id;
  holder_activity = Clock::now();
  if (changed) broadcast_lease_locked(keep);
  return 0;
}

bool WebServer::Impl::lease_release(std::uint64_t id) {
  std::vector<std::shared_ptr<WsSession>> keep;
  std::lock_guard lk(mu);
  if (holder == 0) return true;
  if (holder != id) return false;
  lose_lease_locked(keep);  // nobody in control: the station holds (on_lease_lost)
  return true;
}

void WebServer::Impl::on_ws_closed(std::uint64_t id) {
  --c_clients;
  std::vector<std::shared_ptr<WsSession>> keep;
  std::lock_guard lk(mu);
  ws_sessions.erase(id);
  if (holder == id) lose_lease_locked(keep);
}

void WebServer::Impl::worker_loop() {
  for (;;) {
    Job job;
    {
      std::unique_lock lk(q_mu);
      q_cv.wait(lk, [&] { return q_stop || !queue.empty(); });
      if (queue.empty()) return;
      job = std::move(queue.front());
      queue.pop_front();
      if (q_stop && !job.lease_lost) continue;  // stopping: drop client messages, still stop motion
      if (!job.lease_lost) {
        const auto it = parked.find(job.session->id());
        if (it != parked.end()) {  // this client's previous reply is outstanding: keep its order
          it->second.push_back(std::move(job));
          continue;
        }
        parked.emplace(job.session->id(), std::deque<Job>{});
      }
    }
    if (job.lease_lost) {
      try {
        station.on_lease_lost();
      } catch (const std::exception&) {
        ++c_errors;
      }
      continue;
    }
    // Run even if the client is already gone (a reset followed by a disconnect still counts).
    // The reply may come later, from a station thread (finish_job).
    auto shared = std::make_shared<Job>(std::move(job));
    try {
      station.handle_async(shared->message, shared->epoch, [this, shared, gate = gate](json r) {
        std::lock_guard lk(gate->mu);
        if (gate->open) finish_job(*shared, std::move(r));
      });
    } catch (const std::exception& e) {
      ++c_errors;
      finish_job(*shared, make_reply(nullptr, false, "device", std::string("station error: ") + e.what()));
    }
  }
}

void WebServer::Impl::finish_job(const Job& job, json r) {
  if (!r.is_object()) r = make_reply(nullptr, false, "device", "station returned a non-object reply");
  if (!r.contains("type")) r["type"] = "reply";
  if (job.id)
    r["id"] = *job.id;
  else
    r.erase("id");
  ++c_forwarded;
  job.session->post_reply(std::make_shared<const std::string>(to_text(r)), job.t_in);
  {
    // The client's parked messages go back to the front, in their order.
    std::lock_guard lk(q_mu);
    const auto it = parked.find(job.session->id());
    if (it != parked.end()) {
      for (auto p = it->second.rbegin(); p != it->second.rend(); ++p) queue.push_front(std::move(*p));
      parked.erase(it);
    }
  }
  q_cv.notify_one();
}

std::optional<fs::path> WebServer::Impl::resolve_static(const std::string& path, bool& is_root_page, std::string* refused) const {
  is_root_page = path == "/" || path == "/index.html";
  if (path.empty() || path.front() != '/' || path.find('\\') != std::string::npos) return std::nullopt;
  Root root;
  {
    std::lock_guard lk(roots_mu);
    const Root* best = nullptr;
    for (const auto& r : roots)
      if (path.compare(0, r.prefix.size(), r.prefix) == 0 && (!best || r.prefix.size() > best->prefix.size())) best = &r;
    if (!best) return std::nullopt;
    root = *best;
  }
  // Extra roots serve mesh and texture files only (kMeshTypes): by the requested name, before
  // the file system is touched, and by the file it resolves to (a symlink).
  const bool typed = root.prefix != "/";
  const auto type_refused = [&] {
    if (refused)
      *refused = "404 " + root.prefix + " serves only mesh and texture files (" + std::string(kMeshTypes) + "), not '" +
                 printable(path.substr(path.rfind('/') + 1)) + "'\n";
    return std::nullopt;
  };
  if (typed && !is_mesh_type(std::string_view(path).substr(path.rfind('/') + 1))) return type_refused();
  std::error_code ec;
  const fs::path base = fs::canonical(root.dir, ec);
  if (ec) return std::nullopt;
  fs::path p = base;
  std::string_view rest = std::string_view(path).substr(root.prefix.size());
  bool last_was_dir = rest.empty();
  while (!rest.empty()) {
    const auto slash = rest.find('/');
    const std::string_view seg = rest.substr(0, slash);
    rest = slash == std::string_view::npos ? std::string_view{} : rest.substr(slash + 1);
    last_was_dir = slash != std::string_view::npos && rest.empty();
    if (seg.empty() || seg == ".") continue;
    if (seg.front() == '.') return std::nullopt;  // "..", dotfiles
    p /= std::string(seg);
  }
  if (last_was_dir) p /= "index.html";
  fs::path c = fs::canonical(p, ec);  // resolves symlinks: one that points out of the root fails below
  if (ec || !inside(base, c)) return std::nullopt;
  if (fs::is_directory(c, ec)) {
    c = fs::canonical(c / "index.html", ec);
    if (ec || !inside(base, c)) return std::nullopt;
  }
  if (!fs::is_regular_file(c, ec)) return std::nullopt;
  if (typed && !is_mesh_type(c.filename().string())) return type_refused();
  is_root_page = false;
  return c;
}

// ---------------------------------------------------------------------------------------------
// Connection limits and the Host check (see the block at the end of Impl)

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

void WebServer::Impl::host_check_init(const net::ip::address& listen) {
  listen_address = listen;
  any_ip_host = listen.is_unspecified();
}

std::string WebServer::Impl::accepted_hosts() const {
  const std::string p = ":" + std::to_string(port);
  std::string s = "localhost" + p + ", 127.0.0.1" + p;
  if (listen_address.is_v6()) s += ", [::1]" + p;
  if (!any_ip_host && !listen_address.is_loopback()) s += ", " + url_host + p;
  if (any_ip_host) s += " or any IP address" + p + " (listening on all interfaces; DNS names other than localhost are refused)";
  if (port == 80) s += " (the port may be left out)";
  return s;
}

std::string WebServer::Impl::host_problem(std::string_view host) const {
  bool ok = false;
  if (const auto h = parse_host(host); h && (h->port ? *h->port == port : port == 80)) {
    if (!h->bracketed && h->name == "localhost") {
      ok = true;
    } else if (const auto ip = host_ip(*h)) {
      // A DNS name is what a rebinding page sends; a literal address cannot be rebound.
      ok = any_ip_host || *ip == listen_address || *ip == net::ip::address(net::ip::address_v4::loopback()) ||
           (listen_address.is_v6() && *ip == net::ip::address(net::ip::address_v6::loopback()));
    }
  }
  if (ok) return {};
  return "421 wrong Host '" + printable(host) + "': this station answers to " + accepted_hosts() + "\n";
}

std::optional<std::pair<http::status, std::string>> WebServer::Impl::header_refusal(const http::request<http::string_body>& req) const {
  // Two of either: which one a check, a proxy or a browser would use is not defined.
  if (req.count(http::field::host) > 1) return std::pair{http::status::forbidden, std::string("403 more than one Host header\n")};
  if (req.count(http::field::origin) > 1) return std::pair{http::status::forbidden, std::string("403 more than one Origin header\n")};
  const auto host = req.find(http::field::host);
  if (host == req.end()) {
    if (req.version() < 11) return std::nullopt;  // HTTP/1.0 needs none; browsers always send one
    return std::pair{http::status::bad_request, "400 missing Host header (HTTP/1.1 needs one): this station answers to " + accepted_hosts() + "\n"};
  }
  if (std::string why = host_problem(sv(host->value())); !why.empty()) return std::pair{http::status::misdirected_request, std::move(why)};
  return std::nullopt;
}

// ---------------------------------------------------------------------------------------------

json WebServer::Impl::stats_json() const {
  json j = {{"clients", c_clients.load()},         {"clients_total", c_clients_total.load()},
            {"states_sent", c_states_sent.load()}, {"states_skipped", c_states_skipped.load()},
            {"messages_in", c_messages_in.load()}, {"messages_forwarded", c_forwarded.load()},
            {"errors", c_errors.load()},           {"http_requests", c_http.load()},
            {"estops", c_estops.load()},
            {"telemetry_hz", opt.telemetry_hz},    {"lease_holder", current_holder() ? json(current_holder()) : json(nullptr)}};
  return j;
}

unsigned short WebServer::Impl::start() {
  if (started) throw std::logic_error("WebServer::start() called twice");
  started = true;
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
  allowed_origins = {"http://127.0.0.1" + p, "http://localhost" + p, "http://" + host + p};
  if (addr.is_v6()) allowed_origins.push_back("http://[::1]" + p);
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
      auto s = std::make_shared<HttpSession>(*this, std::move(socket), new_id());
      s->hold_slot(who);
      s->run();
    } else {
      ++c_refused;
      if (conn_refusal_begin()) {
        std::make_shared<HttpSession>(*this, std::move(socket), new_id())->run_refused(std::move(refusal));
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
      const auto text = std::make_shared<const std::string>(to_text(json{{"type", "scene"}, {"scene", station.scene()}}));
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

void WebServer::Impl::schedule_lease_check() {
  if (stopping) return;
  const auto period = std::clamp<Clock::duration>(opt.lease_timeout / 8, std::chrono::milliseconds(5), std::chrono::milliseconds(100));
  lease_timer->expires_after(period);
  lease_timer->async_wait([this](beast::error_code ec) {
    if (!ec) on_lease_check();
  });
}

void WebServer::Impl::on_lease_check() {
  {
    std::vector<std::shared_ptr<WsSession>> keep;
    std::lock_guard lk(mu);
    if (holder != 0 && Clock::now() - holder_activity > opt.lease_timeout) lose_lease_locked(keep);
  }
  schedule_lease_check();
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
  return "http://" + impl_->url_host + ":" + std::to_string(impl_->port) + "/?token=" + impl_->token;
}

unsigned short WebServer::port() const { return impl_->port; }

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
