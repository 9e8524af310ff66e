// The station's HTTP + WebSocket server (docs/api.md "Access"; HTTPS and WSS with ServerOptions::tls):
// static files of the built UI, the
// v1 message API on /ws, the control lease, and the telemetry push. It owns access (token, Origin,
// lease) and rates; everything a message means is the StationApi's business.
//
//   telearm::server::ServerOptions o;            // 127.0.0.1:8080, random token
//   o.static_dir = "/usr/share/telearm/ui";
//   telearm::server::WebServer server(o, station);
//   server.add_static_root("/meshes/", model_dir);  // optional, before or after start()
//   const unsigned short port = server.start();     // binds; its own io_context on 2 threads
//   std::cout << server.url() << "\n";              // http://127.0.0.1:PORT/?token=TOKEN
//   ...
//   server.stop();                                  // also done by the destructor
//
// Threads: two I/O threads (sessions on strands); an `estop` is handled right there, on its
// connection's strand (StationApi::estop_now latches at once and never blocks), from any client,
// whatever other fields or id it has, and voids every message received before it that has not
// run yet. One worker thread passes the other messages to StationApi::handle_async() and
// on_lease_lost() in arrival order; a reply may come later from a station thread (arm, sessions),
// and a client's later messages wait for it, so each client's messages keep their order.
// StationApi::welcome/state/state_seq/scene/scene_version/estop_epoch are called from the I/O threads.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

#include "telearm/server/camera_feed.hpp"
#include "telearm/server/station_api.hpp"

namespace telearm::server {

struct ServerOptions {
  std::string listen = "127.0.0.1";  ///< address to bind ("localhost", IPv4 or IPv6 literal)
  unsigned short port = 8080;        ///< 0 = any free port (start() returns it)
  std::string token;                 ///< empty = random 128-bit hex from std::random_device
  std::string static_dir;            ///< the built UI; empty = a plain page saying it is not built
  double telemetry_hz = 50;          ///< state push rate (clamped to 0.1..1000)
  std::chrono::milliseconds lease_timeout{2000};  ///< lease lost after this long without a message
  std::size_t max_message_bytes = 65536;          ///< larger client messages get `bad_message`
  std::size_t max_send_queue = 64;  ///< replies/welcome/scene/lease queued per client before it is closed
  std::size_t max_pending_per_client = 16;  ///< forwarded messages awaiting the worker; then reading pauses
  // --- connection limits (docs/api.md "Access")
  std::size_t max_connections = 64;              ///< open TCP connections, HTTP and WebSocket; more get 503
  std::size_t max_connections_per_address = 16;  ///< the same, per client IP address
  /// A request (header and its <= 16 KiB body) must arrive within this after the connection opens
  /// or the previous response; otherwise the connection is closed (also bounds keep-alive idling).
  std::chrono::milliseconds header_timeout{5000};
  // --- TLS (docs/api.md "TLS"): HTTPS and WSS on the same port, nothing in clear text
  bool tls = false;             ///< serve TLS 1.2+ with the PEM pair below (tls.hpp makes or checks one)
  std::string tls_cert_file;    ///< certificate chain (PEM)
  std::string tls_key_file;     ///< its private key (PEM)
};

struct ServerCounters {
  std::uint64_t clients = 0;          ///< WebSocket clients connected now
  std::uint64_t clients_total = 0;    ///< WebSocket clients accepted since start()
  std::uint64_t states_sent = 0;      ///< state messages fully written, all clients
  std::uint64_t states_skipped = 0;   ///< states dropped because the client's previous write was busy
  std::uint64_t messages_in = 0;      ///< complete WebSocket messages received
  std::uint64_t messages_forwarded = 0;  ///< passed to StationApi::handle()
  std::uint64_t errors = 0;           ///< bad messages, refused requests, I/O errors, queue overflows
  std::uint64_t http_requests = 0;
  // --- connection limits
  std::uint64_t connections = 0;          ///< TCP connections open now (HTTP and WebSocket)
  std::uint64_t connections_refused = 0;  ///< over max_connections(_per_address): 503 and closed
  std::uint64_t accept_errors = 0;        ///< failed accepts (EMFILE, ...); each waits a back-off before the next
  std::uint64_t timeouts = 0;             ///< connections closed for no request within header_timeout
  std::uint64_t tls_failures = 0;         ///< TLS handshakes that failed (plain HTTP to HTTPS, refused certificate)
  std::uint64_t camera_frames = 0;        ///< camera frames fully written, all pages
  /// Input-to-reply-written latency of the last (up to) 4096 replies, in milliseconds.
  double reply_p50_ms = 0;
  double reply_p99_ms = 0;
  double reply_max_ms = 0;
};

class WebServer {
 public:
  WebServer(ServerOptions options, StationApi& station);
  ~WebServer();  ///< stop()
  WebServer(const WebServer&) = delete;
  WebServer& operator=(const WebServer&) = delete;

  /// Binds and starts serving; returns the port. Throws std::runtime_error if it cannot bind.
  /// Call once.
  unsigned short start();
  /// Closes every connection (close frame "server stopping", sockets cut after 250 ms), joins all
  /// threads; if the lease was held, calls StationApi::on_lease_lost(). Idempotent.
  void stop();

  /// `http://HOST:PORT/?token=TOKEN` (`https://` with options.tls) with the listen address as
  /// HOST (127.0.0.1 for 0.0.0.0 and ::, IPv6 in brackets). Valid after start().
  std::string url() const;
  unsigned short port() const;
  const std::string& token() const;

  /// Serves files under `dir` at `url_prefix` (e.g. "/meshes/"); the longest matching prefix
  /// wins, options.static_dir is "/". Thread-safe; same access rules as the UI.
  void add_static_root(std::string url_prefix, std::string dir);

  ServerCounters counters() const;

  /// The camera relayed on /camera to authenticated pages (docs/api.md "Camera"); before start().
  /// The feed must outlive the server (or stop()).
  void set_camera(CameraFeed* feed);
  /// A new frame is in the feed: every camera page gets it if it is ready. Any thread, cheap.
  void camera_frame_ready();

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace telearm::server
