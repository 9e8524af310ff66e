// ws_session.hpp — internal to src/telearm/server: one WebSocket client (the v1 message API on
// /ws, docs/api.md), made by HttpSession on an authenticated upgrade (ws_session.cpp).
//
// Threads: everything runs on the connection's strand, except the post_* calls, which any thread
// may make (the telemetry tick, lease broadcasts from any strand, the worker, station threads
// through the gate). An `estop` is handled right here (on_estop -> StationApi::estop_now); every
// other forwarded message goes to the worker (WebServer::Impl::enqueue), and reading pauses
// while max_pending_per_client of them are unanswered. Owned by the shared_ptrs of its pending
// handlers (and a Job while its reply is outstanding); the registry holds a weak_ptr.
#pragma once

#include "telearm/api/replies.hpp"
#include "telearm/server/any_stream.hpp"
#include "telearm/server/http_util.hpp"
#include "telearm/server/input_clock.hpp"
#include "telearm/server/web_server.hpp"

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

namespace telearm::server::detail {

struct Outgoing {
  std::shared_ptr<const std::string> data;
  std::optional<Clock::time_point> t_in;  // input arrival, for the reply latency
  bool is_state = false;
};

// ---------------------------------------------------------------------------------------------
// WebSocket session
class WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  /// Takes the upgraded connection's stream (plain or TLS, handshake done) from its HttpSession.
  WsSession(WebServer::Impl& srv, AnyStream&& stream, std::uint64_t id)
      : srv_(srv), strand_(stream.get_executor()), ws_(std::move(stream)), id_(id), kill_timer_(strand_), ping_timer_(strand_) {}
  ~WsSession();

  std::uint64_t id() const { return id_; }

  void run(http::request<http::string_body> req);

  // --- callable from any thread
  void post_control(std::shared_ptr<const std::string> text);
  void post_state(std::shared_ptr<const std::string> text);
  void post_reply(std::shared_ptr<const std::string> text, Clock::time_point t_in);
  void post_close(websocket::close_code code, std::string reason);

 private:
  void do_accept(http::request<http::string_body> req);
  void on_accept(beast::error_code ec);
  void do_read();
  void on_read(beast::error_code ec, std::size_t);
  void reply(const json& r, Clock::time_point t_in);
  void reply_error(const json* id, api::ErrorCode code, std::string error, Clock::time_point t_in);
  void on_message(bool oversize, std::string_view text);
  void on_estop(const json& id, Clock::time_point t_in);
  void on_state(std::shared_ptr<const std::string> text);
  void send_control(Outgoing out);
  void do_write();
  void on_write(beast::error_code ec, std::size_t);
  void begin_close(const websocket::close_reason& reason, std::chrono::milliseconds cut_after);
  // The link clock (input_clock.hpp): a ping every kPingInterval, its pong's round trip.
  void schedule_ping();
  void on_control(websocket::frame_type kind, beast::string_view payload);

  // The connection is over (read/write error, close done, or cut): release everything once.
  void finish();

  WebServer::Impl& srv_;
  net::any_io_executor strand_;
  websocket::stream<AnyStream> ws_;
  const std::uint64_t id_;
  net::steady_timer kill_timer_;
  net::steady_timer ping_timer_;
  static constexpr std::chrono::milliseconds kPingInterval{500};
  InputClock clock_;
  bool pinging_ = false;
  std::uint64_t ping_no_ = 0;
  std::optional<std::pair<std::uint64_t, Clock::time_point>> ping_out_;  // the unanswered ping
  beast::flat_buffer rbuf_;
  bool overflow_ = false;
  bool open_ = false, closing_ = false, finished_ = false, writing_ = false, paused_ = false;
  std::size_t pending_ = 0;  // forwarded messages not yet answered
  static constexpr std::chrono::milliseconds kSessionsInterval{250};
  Clock::time_point last_sessions_{};
  std::deque<Outgoing> ctrl_;
  std::shared_ptr<const std::string> pending_state_;
  Outgoing cur_;
};

}  // namespace telearm::server::detail
