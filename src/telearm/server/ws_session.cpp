// ws_session.cpp — the WebSocket session (see ws_session.hpp; threads: server_impl.hpp).
#include "telearm/server/ws_session.hpp"

#include "telearm/api/messages.hpp"

#include "telearm/server/server_impl.hpp"

#include <algorithm>
#include <exception>
#include <utility>

namespace telearm::server::detail {

WsSession::~WsSession() {
  srv_.remove_ws_entry(id_);
}

void WsSession::run(http::request<http::string_body> req) {
  net::dispatch(strand_, [self = shared_from_this(), req = std::move(req)]() mutable { self->do_accept(std::move(req)); });
}

void WsSession::post_control(std::shared_ptr<const std::string> text) {
  net::post(strand_, [self = shared_from_this(), text = std::move(text)]() mutable {
    self->send_control(Outgoing{std::move(text), std::nullopt, false});
  });
}

void WsSession::post_state(std::shared_ptr<const std::string> text) {
  net::post(strand_, [self = shared_from_this(), text = std::move(text)]() mutable { self->on_state(std::move(text)); });
}

void WsSession::post_reply(std::shared_ptr<const std::string> text, Clock::time_point t_in) {
  net::post(strand_, [self = shared_from_this(), text = std::move(text), t_in]() mutable {
    self->send_control(Outgoing{std::move(text), t_in, false});
    if (self->pending_ > 0) --self->pending_;
    if (self->paused_ && self->pending_ < self->srv_.opt.max_pending_per_client) {
      self->paused_ = false;
      self->do_read();
    }
  });
}

void WsSession::post_close(websocket::close_code code, std::string reason) {
  net::post(strand_, [self = shared_from_this(), code, reason = std::move(reason)] {
    self->begin_close(websocket::close_reason(code, reason), std::chrono::milliseconds(250));
  });
}

void WsSession::do_accept(http::request<http::string_body> req) {
  websocket::stream_base::timeout t{};
  t.handshake_timeout = std::chrono::seconds(5);
  t.idle_timeout = std::chrono::seconds(20);  // pings when idle; a peer that never answers is dropped
  t.keep_alive_pings = true;
  ws_.set_option(t);
  ws_.set_option(websocket::stream_base::decorator(
      [](websocket::response_type& res) { res.set(http::field::server, "telearm"); }));
  // Messages above max_message_bytes are read and discarded (bad_message); only an absurd one
  // closes the connection.
  ws_.read_message_max(std::max<std::size_t>(16U << 20U, 16 * srv_.opt.max_message_bytes));
  ws_.auto_fragment(false);
  ws_.async_accept(req, beast::bind_front_handler(&WsSession::on_accept, shared_from_this()));
}

void WsSession::on_accept(beast::error_code ec) {
  if (ec) {
    ++srv_.c_errors;
    return;
  }
  if (srv_.stopping) {
    begin_close(websocket::close_reason(websocket::close_code::going_away, "server stopping"), std::chrono::milliseconds(250));
    return;
  }
  open_ = true;
  srv_.add_ws(id_, shared_from_this());
  ws_.control_callback([this](websocket::frame_type kind, beast::string_view payload) { on_control(kind, payload); });
  schedule_ping();
  send_control(Outgoing{std::make_shared<const std::string>(to_text(api::addressed(srv_.station_welcome(), id_, nullptr))), std::nullopt, false});
  do_read();
}

void WsSession::do_read() {
  if (closing_ || finished_ || paused_) return;
  ws_.async_read_some(rbuf_, kReadChunk, beast::bind_front_handler(&WsSession::on_read, shared_from_this()));
}

void WsSession::on_read(beast::error_code ec, std::size_t) {
  if (ec) return finish();
  if (closing_) {
    rbuf_.clear();
    return;
  }
  if (rbuf_.size() > srv_.opt.max_message_bytes) {
    overflow_ = true;
    rbuf_.clear();
  }
  if (!ws_.is_message_done()) return do_read();
  const bool over = overflow_;
  overflow_ = false;
  const auto data = rbuf_.data();
  const std::string_view text(static_cast<const char*>(data.data()), data.size());
  on_message(over, text);
  rbuf_.clear();
  do_read();
}

void WsSession::reply(const json& r, Clock::time_point t_in) {
  send_control(Outgoing{std::make_shared<const std::string>(to_text(r)), t_in, false});
}

void WsSession::reply_error(const json* id, api::ErrorCode code, std::string error, Clock::time_point t_in) {
  ++srv_.c_errors;
  reply(api::encode(api::Reply::failure(id ? *id : json(nullptr), code, std::move(error))), t_in);
}

void WsSession::on_message(bool oversize, std::string_view text) {
  const auto t_in = Clock::now();
  ++srv_.c_messages_in;
  srv_.note_activity(id_);  // any message from the holder keeps the lease
  if (oversize)
    return reply_error(nullptr, api::ErrorCode::bad_message, "message larger than " + std::to_string(srv_.opt.max_message_bytes) + " bytes", t_in);
  json msg = json::parse(text.begin(), text.end(), nullptr, false);
  if (msg.is_discarded()) return reply_error(nullptr, api::ErrorCode::bad_message, "malformed JSON", t_in);
  // Every message is decoded through the registry (src/telearm/api) here: fields, kinds and
  // ranges; a message that does not decode is answered at once and never queued. The e-stop
  // decodes whatever else it holds, and is obeyed here on the connection's strand, from anyone
  // (docs/api.md "E-stop"): it never waits for the worker or the device.
  api::Message m;
  try {
    m = api::decode(msg, srv_.dof);
  } catch (const api::DecodeError& e) {
    return reply_error(e.id().is_null() ? nullptr : &e.id(), api::ErrorCode::bad_message, e.what(), t_in);
  }
  if (m.is<api::Estop>()) return on_estop(m.id, t_in);  // never judged by its timing: always obeyed
  const json* id = m.id.is_null() ? nullptr : &m.id;
  const std::string_view type = m.type();
  // Out-of-order and too old inputs are dropped; the rest carry the client's window and scale.
  const InputVerdict verdict = clock_.judge(m, t_in);
  if (!verdict.accepted) return reply_error(id, api::ErrorCode::stale_input, verdict.why, t_in);
  m.timing = verdict.timing;
  if (m.is<api::Hello>()) return reply(api::addressed(srv_.station_welcome(), id_, m.id), t_in);
  if (m.is<api::Heartbeat>()) return reply(api::encode(api::Reply::success(m.id)), t_in);
  if (const auto* lease = std::get_if<api::Lease>(&m.command)) {
    if (lease->action == api::LeaseAction::take) {
      const std::uint64_t other = srv_.lease_take(id_);
      if (other != 0) return reply_error(id, api::ErrorCode::no_lease, "lease: held by client " + std::to_string(other), t_in);
      return reply(api::encode(api::Reply::success(m.id, {{"holder", id_}})), t_in);
    }
    if (!srv_.lease_release(id_)) return reply_error(id, api::ErrorCode::no_lease, "lease: held by another client", t_in);
    return reply(api::encode(api::Reply::success(m.id, {{"holder", nullptr}})), t_in);
  }
  // Who may send what is the registry's (src/telearm/api).
  if (m.spec->runs == api::Runs::script)
    return reply_error(id, api::ErrorCode::bad_message, std::string(type) + ": only `telearm script` knows this message", t_in);
  if (m.spec->needs_lease && !srv_.is_holder(id_)) {
    const std::uint64_t h = srv_.current_holder();
    return reply_error(id, api::ErrorCode::no_lease,
                       std::string(type) + ": needs the control lease (" +
                           (h ? "held by client " + std::to_string(h) : std::string("take it with {\"type\":\"lease\",\"action\":\"take\"}")) + ")",
                       t_in);
  }
  // `sessions` scans the recordings database: one at a time per client, a few per second.
  if (m.is<api::Sessions>()) {
    if (t_in - last_sessions_ < kSessionsInterval)
      return reply_error(id, api::ErrorCode::rate_limited,
                         "sessions: at most one request per " + std::to_string(kSessionsInterval.count()) + " ms per client; try again shortly", t_in);
    last_sessions_ = t_in;
  }
  WebServer::Impl::Job job;
  job.session = shared_from_this();
  if (id) job.id = *id;
  job.message = std::move(m);
  job.t_in = t_in;
  job.epoch = srv_.station.estop_epoch();  // a later e-stop voids this message if it has not run yet
  srv_.enqueue(std::move(job));
  if (++pending_ >= srv_.opt.max_pending_per_client) paused_ = true;  // backpressure: stop reading
}

void WsSession::on_estop(const json& id, Clock::time_point t_in) {  // id: echoed as it came, any type
  ++srv_.c_estops;
  std::weak_ptr<WsSession> weak = weak_from_this();
  auto gate = srv_.gate;
  try {
    srv_.station.estop_now([weak, gate, id](bool ok, const std::string& why) {
      // From the station's e-stop thread: the device's answer, to this client if still here.
      const json m = api::encode(api::EstopConfirmed{id, ok, ok ? std::string() : why});
      std::lock_guard lk(gate->mu);
      if (!gate->open) return;
      if (auto self = weak.lock()) self->post_control(std::make_shared<const std::string>(to_text(m)));
    });
  } catch (const std::exception& e) {
    ++srv_.c_errors;
    return reply(api::encode(api::Reply::failure(id, api::ErrorCode::device, std::string("e-stop: ") + e.what())), t_in);
  }
  reply(api::encode(api::Reply::success(id, {{"latched", true}})), t_in);
}

void WsSession::on_state(std::shared_ptr<const std::string> text) {
  if (!open_ || closing_) return;
  if (pending_state_) ++srv_.c_states_skipped;  // latest value: the unsent one is replaced
  pending_state_ = std::move(text);
  if (writing_) {
    // A write is in progress; the state waits in the single slot (counted as skipped when the
    // next tick replaces it).
    return;
  }
  do_write();
}

void WsSession::send_control(Outgoing out) {
  if (!open_ || closing_) return;
  if (ctrl_.size() >= srv_.opt.max_send_queue) {
    ++srv_.c_errors;
    begin_close(websocket::close_reason(websocket::close_code::policy_error, "send queue overflow (client not reading)"),
                std::chrono::milliseconds(250));
    return;
  }
  ctrl_.push_back(std::move(out));
  do_write();
}

void WsSession::do_write() {
  if (writing_ || closing_) return;
  if (!ctrl_.empty()) {
    cur_ = std::move(ctrl_.front());
    ctrl_.pop_front();
  } else if (pending_state_) {
    cur_ = Outgoing{std::move(pending_state_), std::nullopt, true};
    pending_state_.reset();
  } else {
    return;
  }
  writing_ = true;
  ws_.text(true);
  ws_.async_write(net::buffer(*cur_.data), beast::bind_front_handler(&WsSession::on_write, shared_from_this()));
}

void WsSession::on_write(beast::error_code ec, std::size_t) {
  writing_ = false;
  if (ec) {
    cur_ = {};
    return finish();
  }
  if (cur_.is_state) ++srv_.c_states_sent;
  if (cur_.t_in) srv_.record_latency(Clock::now() - *cur_.t_in);
  cur_ = {};
  do_write();
}

void WsSession::begin_close(const websocket::close_reason& reason, std::chrono::milliseconds cut_after) {
  if (closing_ || finished_) return;
  closing_ = true;
  ctrl_.clear();
  pending_state_.reset();
  kill_timer_.expires_after(cut_after);
  kill_timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
    if (!ec) self->finish();  // the peer did not complete the close handshake in time
  });
  ws_.async_close(reason, [self = shared_from_this()](beast::error_code) { self->finish(); });
}

void WsSession::schedule_ping() {
  ping_timer_.expires_after(kPingInterval);
  ping_timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
    if (ec || self->closing_ || self->finished_) return;
    // One ping at a time (Beast allows one); an unanswered one is given up after 5 s, so a
    // client that ignores pings is simply not measured (the idle timeout drops a dead one).
    if (!self->pinging_ && (!self->ping_out_ || Clock::now() - self->ping_out_->second > std::chrono::seconds(5))) {
      self->pinging_ = true;
      self->ping_out_.emplace(++self->ping_no_, Clock::now());
      const std::string payload = "telearm " + std::to_string(self->ping_no_);
      self->ws_.async_ping(websocket::ping_data(payload.c_str()), [self](beast::error_code) { self->pinging_ = false; });
    }
    self->schedule_ping();
  });
}

void WsSession::on_control(websocket::frame_type kind, beast::string_view payload) {
  if (kind != websocket::frame_type::pong || !ping_out_) return;
  if (payload != "telearm " + std::to_string(ping_out_->first)) return;  // Beast's own idle pings, or a stale answer
  const auto now = Clock::now();
  clock_.on_pong(now - ping_out_->second, now);
  ping_out_.reset();
  const InputClockStats st = clock_.stats();
  api::LinkReport r;
  r.rtt_ms = st.rtt_ms;
  r.rtt_min_ms = st.rtt_min_ms;
  r.jitter_ms = st.jitter_ms;
  r.stale_after_ms = st.stale_after_ms;
  r.speed_scale = st.speed_scale;
  r.last_age_ms = st.last_age_ms;
  r.dropped_old = st.dropped_old;
  r.dropped_out_of_order = st.dropped_out_of_order;
  send_control(Outgoing{std::make_shared<const std::string>(to_text(api::encode(r))), std::nullopt, false});
}

// The connection is over (read/write error, close done, or cut): release everything once.
void WsSession::finish() {
  if (finished_) return;
  finished_ = true;
  closing_ = true;
  ctrl_.clear();
  pending_state_.reset();
  kill_timer_.cancel();
  ping_timer_.cancel();
  beast::get_lowest_layer(ws_).close();  // aborts whatever is still pending
  if (open_) {
    open_ = false;
    srv_.on_ws_closed(id_);
  }
}

}  // namespace telearm::server::detail
