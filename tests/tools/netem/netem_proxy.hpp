// netem_proxy.hpp — a userspace impaired-network TCP proxy for tests (docs/netem.md). This
// machine's kernel has no netem qdisc, so the remote-operation tests put this proxy between a
// browser (or a WebSocket test client) and `telearm run`: it accepts on 127.0.0.1, opens one
// upstream connection per accepted one, and forwards each direction through a shaper that adds
// one-way delay, seeded jitter, a bandwidth cap, periodic stalls and connection drops.
//
// Rules every direction keeps (docs/netem.md "Ordering" and "Back-pressure"):
//  - bytes are never reordered or changed: a chunk (what one read returned) is due at
//    max(previous chunk's due time, arrival + delay + jitter sample);
//  - a chunk is written no earlier than its due time, nor inside a stall, nor faster than the
//    rate cap allows;
//  - a direction holds at most max_held_bytes: when that is reached it stops reading its source
//    (TCP's own flow control then pushes back on the sender), so a stall cannot buffer without
//    bound.
//
// All sockets live on one io_context thread of the proxy's own; the public calls are safe from
// any thread.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

namespace telearm::netem {

class Connection;  // netem_proxy.cpp

/// How one direction of the link is impaired. Zero turns an impairment off.
struct LinkOptions {
  std::int64_t delay_ms = 0;        // one-way delay added to every chunk
  std::int64_t jitter_ms = 0;       // extra delay per chunk, uniform in [0, jitter_ms] (seeded)
  std::int64_t rate_bytes_s = 0;    // token-bucket cap shared by all connections; 0: unlimited
  std::int64_t stall_every_ms = 0;  // a stall starts every stall_every_ms after the proxy starts
  std::int64_t stall_ms = 0;        // ... and holds all delivery for stall_ms (< stall_every_ms)
};

/// When a connection is cut (both sides reset: docs/netem.md "Drops"). Zero turns a rule off.
struct DropOptions {
  std::int64_t after_ms = 0;     // this long after the connection was accepted
  std::int64_t after_bytes = 0;  // once this many bytes were delivered, both directions together
  double per_second = 0.0;       // probability, drawn once a second per connection (seeded)
};

struct Options {
  std::string listen_host = "127.0.0.1";  // an IP address, or "localhost"
  unsigned short listen_port = 0;         // 0: any free port (see Proxy::port())
  std::string target_host = "127.0.0.1";  // resolved once, at start
  unsigned short target_port = 0;
  LinkOptions up;    // client -> server
  LinkOptions down;  // server -> client
  DropOptions drop;
  std::uint64_t seed = 1;                  // jitter and drop draws: the same seed, the same draws
  std::int64_t max_held_bytes = 1 << 20;   // per direction of each connection (back-pressure)
  std::int64_t read_chunk_bytes = 16384;   // the most one read takes
};

/// Limits the option checks use (and docs/netem.md names).
inline constexpr std::int64_t kMaxDelayMs = 600000;
inline constexpr std::int64_t kMaxRateBytesS = std::int64_t{1} << 40;
inline constexpr std::int64_t kMaxHeldBytes = std::int64_t{1} << 30;

/// "" when the options are usable, else a message naming the field, what it expects and what
/// it got.
std::string validate(const Options& o);

struct Stats {
  std::uint64_t connections = 0;        // open now
  std::uint64_t connections_total = 0;  // accepted since start
  std::uint64_t connect_failures = 0;   // accepted, but the target refused or failed
  std::uint64_t drops = 0;              // connections cut by a drop rule, drop_all() or `drop`
  std::uint64_t bytes_up = 0, bytes_down = 0;    // delivered (written to the far side)
  std::uint64_t chunks_up = 0, chunks_down = 0;  // reads taken from the near side
  std::uint64_t held_bytes = 0;                  // held now, all connections and directions
  std::uint64_t max_held_bytes = 0;              // the most one direction of one connection held
};

/// One JSON object on one line (no newline), the `stats` command's answer.
std::string to_json(const Stats& s);

class Proxy {
 public:
  /// Validates (std::invalid_argument), resolves the target and binds the listener
  /// (std::runtime_error), then starts the io thread; connections are accepted from here on.
  explicit Proxy(Options opt);
  ~Proxy();  // stop()
  Proxy(const Proxy&) = delete;
  Proxy& operator=(const Proxy&) = delete;

  [[nodiscard]] unsigned short port() const;
  [[nodiscard]] std::string listen_address() const;  // "127.0.0.1:PORT"
  /// The time the periodic stalls count from (a stall starts at epoch + k * stall_every_ms, k >= 1).
  [[nodiscard]] std::chrono::steady_clock::time_point epoch() const;

  /// New impairments, for chunks read from now on (held chunks keep their due times; stalls,
  /// rate caps and drop rules apply at once). listen_*, target_*, seed, max_held_bytes and
  /// read_chunk_bytes are fixed at start and taken from the running options, whatever `opt`
  /// says. Throws std::invalid_argument (and changes nothing) if validate() refuses `opt`.
  void set_options(const Options& opt);
  [[nodiscard]] Options options() const;
  /// Holds all delivery, both directions of every connection, until now + d (a longer stall
  /// already running is kept).
  void stall_for(std::chrono::milliseconds d);
  /// Cuts every open connection (both sides reset); returns once they are closed.
  void drop_all();
  [[nodiscard]] Stats stats() const;
  /// Closes the listener and every connection, joins the io thread. Idempotent.
  void stop();

 private:
  friend class Connection;
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

/// What one stdin line did (run_line).
struct LineResult {
  std::string out;    // a line for stdout (the stats JSON), or ""
  std::string error;  // a message for stderr, or "" (a bad line changes nothing)
  bool quit = false;  // `quit`
};

/// One stdin command (docs/netem.md "Commands"): set KEY=VALUE..., stall MS, drop, stats, quit;
/// blank lines and lines starting with '#' do nothing.
LineResult run_line(Proxy& proxy, std::string_view line);

/// "HOST:PORT" or "[V6]:PORT" → host and port; throws std::invalid_argument naming `what`.
void parse_host_port(std::string_view text, std::string_view what, std::string& host, unsigned short& port);

}  // namespace telearm::netem
