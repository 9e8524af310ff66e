// camera_session.cpp — one page's camera view (camera_session.hpp; threads: server_impl.hpp).
#include "telearm/server/camera_session.hpp"

#include "telearm/server/server_impl.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

namespace telearm::server::detail {

CameraSession::~CameraSession() { srv_.remove_camera(id_); }

void CameraSession::run(http::request<http::string_body> req) {
  net::dispatch(strand_, [self = shared_from_this(), req = std::move(req)]() mutable {
    websocket::stream_base::timeout t{};
    t.handshake_timeout = std::chrono::seconds(5);
    t.idle_timeout = std::chrono::seconds(20);
    t.keep_alive_pings = true;
    self->ws_.set_option(t);
    self->ws_.read_message_max(4096);  // acks only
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
  const json m = json::parse(std::string_view(static_cast<const char*>(data.data()), data.size()), nullptr, false);
  rbuf_.clear();
  // {"ack":SEQ}: one frame fewer in flight. Anything else is ignored (the page sends nothing else).
  if (m.is_object() && m.contains("ack") && m["ack"].is_number_unsigned() && in_flight_ > 0) --in_flight_;
  maybe_send();
  do_read();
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
  out_text_ = std::make_shared<const std::string>(to_text(json{{"type", "camera_status"}, {"state", st.state}, {"error", st.error}}));
  writing_ = true;
  ws_.text(true);
  ws_.async_write(net::buffer(*out_text_), [self = shared_from_this()](beast::error_code ec, std::size_t) {
    self->writing_ = false;
    if (ec) return self->finish();
    self->maybe_send();
  });
}

void CameraSession::maybe_send() {
  if (!open_ || finished_ || writing_ || in_flight_ >= kMaxInFlight) return;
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
  ++in_flight_;
  writing_ = true;
  ws_.binary(true);
  ws_.async_write(net::buffer(out_bin_), [self = shared_from_this()](beast::error_code ec, std::size_t) {
    self->writing_ = false;
    if (ec) return self->finish();
    ++self->srv_.c_camera_frames;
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
