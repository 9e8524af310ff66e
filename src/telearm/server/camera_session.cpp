// camera_session.cpp — one page's camera view (camera_session.hpp; threads: server_impl.hpp).
#include "telearm/server/camera_session.hpp"

#include "telearm/server/server_impl.hpp"

#include "telearm/api/replies.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <utility>

namespace telearm::server::detail {

CameraSession::~CameraSession() { srv_.remove_camera(id_); }

void CameraSession::run(http::request<http::string_body> req) {
  net::dispatch(strand_, [self = shared_from_this(), req = std::move(req)]() mutable {
    websocket::stream_base::timeout t{};
    t.handshake_timeout = std::chrono::seconds(5);
    t.idle_timeout = std::chrono::seconds(20);
    t.keep_alive_pings = true;
    self->ws_.set_option(t);
    self->ws_.read_message_max(kCloseMessageBytes);  // Beast closes with 1009 beyond this
    self->ws_.async_accept(req, beast::bind_front_handler(&CameraSession::on_accept, self));
  });
}

void CameraSession::post_frame_ready() {
  net::post(strand_, [self = shared_from_this()] { self->maybe_send(); });
}

void CameraSession::post_close() {
  net::post(strand_, [self = shared_from_this()] {
    if (!self->open_) return self->finish();
    self->ws_.async_close(websocket::close_reason(websocket::close_code::going_away, "server stopping"),
                          [self](beast::error_code) { self->finish(); });
  });
}

void CameraSession::on_accept(beast::error_code ec) {
  if (ec || srv_.stopping) return finish();
  open_ = true;
  send_status_if_changed();
  schedule_status();
  do_read();
  maybe_send();
}

void CameraSession::do_read() {
  ws_.async_read(rbuf_, beast::bind_front_handler(&CameraSession::on_read, shared_from_this()));
}

void CameraSession::on_read(beast::error_code ec, std::size_t) {
  if (ec) return finish();
  const auto data = rbuf_.data();
  const std::string_view text(static_cast<const char*>(data.data()), data.size());
  const auto quoted = [&] { return "'" + printable(text.substr(0, 60)) + (text.size() > 60 ? "...'" : "'"); };
  if (text.size() > kMaxMessageBytes) {
    refuse("camera: expected {\"ack\":SEQ} messages of at most " + std::to_string(kMaxMessageBytes) + " bytes, got one of " +
           std::to_string(text.size()) + " bytes");
  } else if (ws_.got_binary()) {
    refuse("camera: expected a text message {\"ack\":SEQ}, got a binary message of " + std::to_string(text.size()) + " bytes");
  } else {
    const json m = json::parse(text, nullptr, false);
    if (!m.is_object() || !m.contains("ack") || !m["ack"].is_number_unsigned() || m.size() != 1) {
      refuse("camera: expected {\"ack\":SEQ} (SEQ the seq of a frame received), got " + quoted());
    } else {
      const auto seq = m["ack"].get<std::uint64_t>();
      const auto it = seq == 0 ? in_flight_.end() : std::find(in_flight_.begin(), in_flight_.end(), seq);
      if (it == in_flight_.end()) {
        std::string waiting;
        for (const auto s : in_flight_)
          if (s != 0) waiting += (waiting.empty() ? "" : ", ") + std::to_string(s);
        refuse("camera: ack for frame " + std::to_string(seq) + ", which is not awaiting one (awaiting: " +
               (waiting.empty() ? std::string("none") : waiting) + ")");
      } else {
        *it = 0;  // one frame fewer in flight
      }
    }
  }
  rbuf_.clear();
  maybe_send();
  do_read();
}

void CameraSession::refuse(std::string why) {
  ++srv_.c_errors;
  if (!refusal_.empty()) ++refused_unsent_;
  if (refused_unsent_ > 0) why += " (" + std::to_string(refused_unsent_) + " more refused before this reply could be sent)";
  refusal_ = to_text(api::encode(api::Reply::failure(nullptr, api::ErrorCode::bad_message, std::move(why))));
  send_refusal_if_pending();
}

bool CameraSession::send_refusal_if_pending() {
  if (refusal_.empty() || writing_ || !open_ || finished_) return false;
  refused_unsent_ = 0;
  write_text(std::exchange(refusal_, {}));
  return true;
}

void CameraSession::write_text(std::string text) {
  out_text_ = std::make_shared<const std::string>(std::move(text));
  writing_ = true;
  ws_.text(true);
  ws_.async_write(net::buffer(*out_text_), [self = shared_from_this()](beast::error_code ec, std::size_t) {
    self->writing_ = false;
    if (ec) return self->finish();
    if (self->send_refusal_if_pending()) return;
    self->send_status_if_changed();
    self->maybe_send();
  });
}

void CameraSession::schedule_status() {
  status_timer_.expires_after(std::chrono::seconds(1));
  status_timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
    if (ec || self->finished_) return;
    self->send_status_if_changed();
    self->schedule_status();
  });
}

void CameraSession::send_status_if_changed() {
  const CameraFeedStatus st = feed_.status();
  if (st.state == last_state_ || writing_) return;  // a busy writer: the next round sends it
  last_state_ = st.state;
  write_text(to_text(json{{"type", "camera_status"}, {"state", st.state}, {"error", st.error}}));
}

void CameraSession::maybe_send() {
  const auto slot = std::find(in_flight_.begin(), in_flight_.end(), std::uint64_t{0});
  if (!open_ || finished_ || writing_ || slot == in_flight_.end()) return;
  const CameraFeedFrame f = feed_.latest();
  if (f.seq == 0 || f.seq <= last_sent_ || !f.jpeg) return;
  const double age_ms = std::chrono::duration<double, std::milli>(Clock::now() - f.captured).count();
  const std::string header = to_text(json{{"seq", f.seq},
                                          {"width", f.width},
                                          {"height", f.height},
                                          {"capture_unix_ms", static_cast<double>(f.capture_unix_us) / 1000.0},
                                          {"age_at_send_ms", std::round(age_ms * 10) / 10}});
  const auto n = static_cast<std::uint32_t>(header.size());
  out_bin_.clear();
  out_bin_.reserve(4 + header.size() + f.jpeg->size());
  for (int shift = 24; shift >= 0; shift -= 8) out_bin_.push_back(static_cast<char>((n >> static_cast<unsigned>(shift)) & 0xFFU));
  out_bin_ += header;
  out_bin_ += *f.jpeg;
  last_sent_ = f.seq;
  *slot = f.seq;
  writing_ = true;
  ws_.binary(true);
  ws_.async_write(net::buffer(out_bin_), [self = shared_from_this()](beast::error_code ec, std::size_t) {
    self->writing_ = false;
    if (ec) return self->finish();
    ++self->srv_.c_camera_frames;
    if (self->send_refusal_if_pending()) return;
    self->send_status_if_changed();
    self->maybe_send();
  });
}

void CameraSession::finish() {
  if (finished_) return;
  finished_ = true;
  open_ = false;
  status_timer_.cancel();
  beast::get_lowest_layer(ws_).close();
}

}  // namespace telearm::server::detail
