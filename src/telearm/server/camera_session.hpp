// camera_session.hpp — internal to src/telearm/server: one page's camera view on /camera
// (docs/api.md "Camera"), made by HttpSession on an authenticated upgrade when a CameraFeed is set.
//
// Each frame is one binary WebSocket message: a 4-byte big-endian header length N, N bytes of
// JSON {"seq","width","height","capture_unix_ms","age_at_send_ms"}, then the JPEG. The page answers
// every frame with {"ack":SEQ}; at most kMaxInFlight frames are unanswered, and when a frame is
// due the newest one is sent, so a slow page or link gets fewer, newer frames, never a queue.
// Text {"type":"camera_status",...} is sent on connect and when the feed's state changes.
// Anything but the ack of a frame in flight is answered with a reply {"ok":false,
// "code":"bad_message","error":...} saying what was expected and what came (the newest one
// waits for the writer; more meanwhile are counted in it); a message over kMaxMessageBytes is
// refused so, and one over kCloseMessageBytes closes the connection (Beast's 1009, too big).
//
// Threads: everything on the connection's strand; post_frame_ready / post_close from any thread.
#pragma once

#include "telearm/server/any_stream.hpp"
#include "telearm/server/camera_feed.hpp"
#include "telearm/server/http_util.hpp"
#include "telearm/server/web_server.hpp"

#include <array>
#include <cstdint>
#include <memory>
#include <string>

namespace telearm::server::detail {

class CameraSession : public std::enable_shared_from_this<CameraSession> {
 public:
  static constexpr int kMaxInFlight = 2;
  static constexpr std::size_t kMaxMessageBytes = 4096;     // acks only: a longer one is refused
  static constexpr std::size_t kCloseMessageBytes = 65536;  // and beyond this the connection is closed (1009)

  CameraSession(WebServer::Impl& srv, AnyStream&& stream, std::uint64_t id, CameraFeed& feed)
      : srv_(srv), strand_(stream.get_executor()), ws_(std::move(stream)), id_(id), feed_(feed), status_timer_(strand_) {}
  ~CameraSession();

  void run(http::request<http::string_body> req);
  void post_frame_ready();
  void post_close();

 private:
  void on_accept(beast::error_code ec);
  void do_read();
  void on_read(beast::error_code ec, std::size_t);
  void maybe_send();
  void send_status_if_changed();
  void refuse(std::string why);  // a bad_message reply, when the writer is free
  bool send_refusal_if_pending();
  void write_text(std::string text);  // writer free: a text message, then the next thing due
  void schedule_status();
  void finish();

  WebServer::Impl& srv_;
  net::any_io_executor strand_;
  websocket::stream<AnyStream> ws_;
  const std::uint64_t id_;
  CameraFeed& feed_;
  net::steady_timer status_timer_;
  beast::flat_buffer rbuf_;
  bool open_ = false, writing_ = false, finished_ = false;
  std::array<std::uint64_t, kMaxInFlight> in_flight_{};  // the seqs sent and not acked; 0: a free slot
  std::uint64_t last_sent_ = 0;
  std::string refusal_;      // the bad_message reply waiting for the writer ("" for none)
  std::uint64_t refused_unsent_ = 0;  // refusals overtaken by a newer one before it went
  std::string last_state_;
  std::shared_ptr<const std::string> out_text_;  // a status message being written
  std::string out_bin_;                          // the frame being written (header + JPEG)
};

}  // namespace telearm::server::detail
