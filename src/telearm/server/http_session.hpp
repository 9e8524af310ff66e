// http_session.hpp — internal to src/telearm/server: one HTTP connection (http_session.cpp):
// static files of the UI and the extra roots (WebServer::Impl::resolve_static), /api/welcome,
// the token (query or cookie), the Host/Origin checks, 413/431 for oversized requests, and the
// hand-over of an authenticated /ws upgrade to a WsSession (which keeps the connection's slot).
//
// Threads: everything runs on the connection's strand; post_close() may be called from any
// thread (stop()). Made by the accept loop (web_server.cpp), which either admits it (hold_slot,
// run) or has it answer 503 (run_refused); owned by the shared_ptrs of its pending handlers, the
// registry holds a weak_ptr. ~HttpSession gives the connection-limit slot back.
#pragma once

#include "telearm/server/any_stream.hpp"
#include "telearm/server/http_util.hpp"
#include "telearm/server/web_server.hpp"

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

namespace telearm::server::detail {

// ---------------------------------------------------------------------------------------------
// HTTP session (static files, /api/*, and the WebSocket upgrade hand-over)
class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  /// `tls`: the server's TLS context (ServerOptions::tls), or null for plain HTTP.
  HttpSession(WebServer::Impl& srv, tcp::socket&& socket, net::ssl::context* tls, std::uint64_t id)
      : srv_(srv), stream_(std::move(socket), tls), id_(id) {}
  ~HttpSession();

  /// The connection-limit slot (conn_admit) this connection holds until it closes.
  void hold_slot(net::ip::address a) { slot_ = std::move(a); }

  void run();
  /// Over a connection limit (conn_refusal_begin done): 503 without reading a request, then close.
  void run_refused(std::string text);
  void post_close();

 private:
  // TLS: the handshake (within header_timeout) before `then`; plain: `then` at once.
  template <class Then>
  void after_handshake(Then then);
  void do_read();
  void on_read(beast::error_code ec, std::size_t);

  // A plain-text error with `Connection: close`, for when there is no usable request.
  void reply_and_close(http::status status, std::string text);

  // After the last response: stop sending, then read and discard what still comes (an oversized
  // body, a pipelined request) until the client closes, for at most kLingerTime / kLingerBytes.
  void linger();
  void do_drain();

  template <class Body>
  void finish_headers(http::response<Body>& res, unsigned version, bool keep_alive);

  template <class Body>
  void send(http::response<Body>&& res);
  void send_text(const http::request<http::string_body>& req, http::status status, std::string body,
                 const char* content_type = "text/plain; charset=utf-8");
  void handle(http::request<http::string_body> req);
  void refuse(const http::request<http::string_body>& req, http::status status, std::string body);

  WebServer::Impl& srv_;
  AnyStream stream_;
  bool upgraded_ = false;  // stream_ went to a WsSession: nothing here may touch it again
  const std::uint64_t id_;
  beast::flat_buffer buf_;
  std::optional<http::request_parser<http::string_body>> parser_;
  bool set_cookie_ = false;
  // connection limits
  std::optional<net::ip::address> slot_;
  bool refusing_ = false;
  std::size_t lingered_ = 0;
};

}  // namespace telearm::server::detail
