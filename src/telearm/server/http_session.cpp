// http_session.cpp — the HTTP session, the static roots (resolve_static) and the Host check
// (see http_session.hpp; threads: server_impl.hpp).
#include "telearm/server/http_session.hpp"

#include "telearm/server/camera_session.hpp"

#include "telearm/server/server_impl.hpp"
#include "telearm/server/ws_session.hpp"

#include <algorithm>
#include <chrono>
#include <string_view>
#include <system_error>
#include <tuple>
#include <utility>

namespace telearm::server {

using namespace detail;  // the server's internal helpers and sessions (http_util.hpp, *_session.hpp)

namespace detail {

namespace {

constexpr std::string_view kCookieName = "telearm_token";

// ---------------------------------------------------------------------------------------------
// Access limits (docs/api.md "Access"): request sizes and times (connection accounting:
// web_server.cpp; the Host header and the file types of the extra static roots: http_util.hpp).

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

HttpSession::~HttpSession() {
  if (slot_) srv_.conn_release(*slot_);
  if (refusing_) srv_.conn_refusal_end();
  srv_.remove_http(id_);
}

template <class Then>
void HttpSession::after_handshake(Then then) {
  if (!stream_.is_tls()) return then();
  // A client that opens a connection and never completes the handshake holds its slot no longer
  // than one that never sends a request.
  stream_.next_layer().expires_after(std::max(srv_.opt.header_timeout, std::chrono::milliseconds(1)));
  stream_.async_handshake([self = shared_from_this(), then = std::move(then)](beast::error_code ec) mutable {
    if (ec) {
      // Plain HTTP to the HTTPS port, a client that refuses the certificate, a scanner: closed.
      ++self->srv_.c_errors;
      ++self->srv_.c_tls_failures;
      return;
    }
    then();
  });
}

void HttpSession::run() {
  srv_.add_http(id_, shared_from_this());
  net::dispatch(stream_.get_executor(), [self = shared_from_this()] {
    self->after_handshake([self] { self->do_read(); });
  });
}

/// Over a connection limit (conn_refusal_begin done): 503 without reading a request, then close.
void HttpSession::run_refused(std::string text) {
  refusing_ = true;
  srv_.add_http(id_, shared_from_this());
  net::dispatch(stream_.get_executor(), [self = shared_from_this(), text = std::move(text)]() mutable {
    self->after_handshake([self, text = std::move(text)]() mutable {
      self->reply_and_close(http::status::service_unavailable, std::move(text));
    });
  });
}

void HttpSession::post_close() {
  net::post(stream_.get_executor(), [self = shared_from_this()] {
    if (!self->upgraded_) self->stream_.next_layer().close();
  });
}

void HttpSession::do_read() {
  if (srv_.stopping) return stream_.next_layer().close();
  parser_.emplace();
  parser_->header_limit(kHeaderLimitBytes);
  parser_->body_limit(kBodyLimitBytes);
  // The whole request within header_timeout, counted from the connection or the last response:
  // an idle or slowly dribbling connection (authenticated or not) holds its slot no longer.
  stream_.next_layer().expires_after(std::max(srv_.opt.header_timeout, std::chrono::milliseconds(1)));
  http::async_read(stream_, buf_, *parser_, beast::bind_front_handler(&HttpSession::on_read, shared_from_this()));
}

void HttpSession::on_read(beast::error_code ec, std::size_t) {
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
void HttpSession::reply_and_close(http::status status, std::string text) {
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
void HttpSession::linger() {
  beast::error_code ec;
  stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
  if (ec) return;  // ~HttpSession closes the socket
  buf_.clear();
  lingered_ = 0;
  stream_.next_layer().expires_after(kLingerTime);
  do_drain();
}

void HttpSession::do_drain() {
  stream_.async_read_some(buf_.prepare(kReadChunk), [self = shared_from_this()](beast::error_code ec, std::size_t n) {
    self->lingered_ += n;
    if (ec || self->lingered_ > kLingerBytes) return;  // closed, timed out, or too much: ~HttpSession closes
    self->do_drain();
  });
}

template <class Body>
void HttpSession::finish_headers(http::response<Body>& res, unsigned version, bool keep_alive) {
  res.version(version);
  res.keep_alive(keep_alive);
  res.set(http::field::server, "telearm");
  res.set("X-Content-Type-Options", "nosniff");
  res.set("Referrer-Policy", "no-referrer");  // the token is in the page URL
  res.set(http::field::cache_control, "no-cache");
  if (set_cookie_)
    res.set(http::field::set_cookie, std::string(kCookieName) + "=" + srv_.token +
                                         (stream_.is_tls() ? "; Path=/; Secure; HttpOnly; SameSite=Strict" : "; Path=/; HttpOnly; SameSite=Strict"));
}

template <class Body>
void HttpSession::send(http::response<Body>&& res) {
  auto sp = std::make_shared<http::response<Body>>(std::move(res));
  const bool close = sp->need_eof();
  stream_.next_layer().expires_after(kWriteTimeout);
  http::async_write(stream_, *sp, [self = shared_from_this(), sp, close](beast::error_code ec, std::size_t) {
    if (ec) return;
    if (close) return self->linger();
    self->do_read();
  });
}

void HttpSession::send_text(const http::request<http::string_body>& req, http::status status, std::string body,
                            const char* content_type) {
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

void HttpSession::handle(http::request<http::string_body> req) {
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
    const bool camera = path && *path == "/camera" && srv_.camera;
    if (!path || (*path != "/ws" && !camera)) return refuse(req, http::status::not_found, "404 not found\n");
    if (!authed)
      return refuse(req, http::status::unauthorized,
                    any_token ? "401 wrong token\n" : "401 missing token: connect to /ws?token=TOKEN (printed by telearm run)\n");
    const auto origin = req.find(http::field::origin);
    const auto host = req.find(http::field::host);
    if (origin != req.end() && !srv_.origin_allowed(sv(origin->value()), host == req.end() ? std::string_view{} : sv(host->value())))
      return refuse(req, http::status::forbidden, "403 foreign Origin: " + std::string(sv(origin->value())) + "\n");
    stream_.next_layer().expires_never();
    const std::uint64_t ws_id = srv_.new_id();
    upgraded_ = true;
    if (camera) {
      auto cam = std::make_shared<CameraSession>(srv_, std::move(stream_), ws_id, *srv_.camera);
      srv_.add_camera(ws_id, cam);
      if (slot_) srv_.conn_adopt_ws(ws_id, *slot_);
      slot_.reset();
      cam->run(std::move(req));
      return;
    }
    auto ws = std::make_shared<WsSession>(srv_, std::move(stream_), ws_id);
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

void HttpSession::refuse(const http::request<http::string_body>& req, http::status status, std::string body) {
  ++srv_.c_errors;
  set_cookie_ = false;
  send_text(req, status, std::move(body));
}

}  // namespace detail

// ---------------------------------------------------------------------------------------------
// Static roots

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
// The Host check (see the block at the end of Impl; the connection limits are in web_server.cpp)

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

}  // namespace telearm::server
