// netem_proxy.cpp — the proxy of netem_proxy.hpp: the accept loop, one Connection per accepted
// socket (its upstream socket and two Pipes, one a direction), the shared token buckets, the
// stall gate, the drop rules, and the stdin command parser (run_line). Everything that touches
// a socket runs on the proxy's one io_context thread; the options and the manual stall are
// behind a mutex, the counters are atomics, so the public calls work from any thread.
#include "netem_proxy.hpp"

#include <utility>  // before Asio: its awaitable.hpp uses std::exchange without it

#include <boost/asio.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <charconv>
#include <cmath>
#include <deque>
#include <future>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <utility>
#include <vector>

namespace telearm::netem {

namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;
using std::chrono::microseconds;

namespace {

constexpr int kUp = 0, kDown = 1;  // pipe index: client -> server, server -> client
constexpr std::int64_t kMaxDropAfterMs = std::int64_t{1} << 40;
constexpr std::int64_t kMaxReadChunkBytes = std::int64_t{1} << 24;
constexpr milliseconds kAcceptBackoff{50};  // after a failed accept (e.g. out of descriptors)

// splitmix64: spreads (seed, connection, stream) into independent generator seeds, so a
// connection's draws depend only on the seed and its accept order, never on other connections.
std::uint64_t mix(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

std::uint64_t stream_seed(std::uint64_t seed, std::uint64_t connection, std::uint64_t stream) {
  return mix(mix(mix(seed) ^ connection) ^ stream);
}

// Uniform in [0, 1) from the top 53 bits: the same on every standard library (the standard's
// distributions are not specified bit for bit; mt19937_64 is).
double unit(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

microseconds jitter_sample(std::mt19937_64& rng, std::int64_t jitter_ms) {
  const double u = unit(rng);  // drawn even when jitter is 0, so set jitter_ms keeps the stream
  return microseconds(std::llround(u * static_cast<double>(jitter_ms) * 1000.0));
}

// The end of the periodic stall that `t` falls in, or `t` when it falls in none. Stall k >= 1
// covers [epoch + k * every, epoch + k * every + stall).
Clock::time_point after_periodic_stall(const LinkOptions& l, Clock::time_point epoch, Clock::time_point t) {
  if (l.stall_every_ms <= 0 || l.stall_ms <= 0 || t < epoch) return t;
  const auto every = milliseconds(l.stall_every_ms);
  const auto k = (t - epoch) / every;
  if (k < 1) return t;
  const auto start = epoch + k * every;
  const auto end = start + milliseconds(l.stall_ms);
  return t < end ? end : t;
}

std::string check_range(const std::string& field, std::int64_t v, std::int64_t lo, std::int64_t hi, const char* unit_name) {
  if (v >= lo && v <= hi) return {};
  return field + ": expected " + std::to_string(lo) + ".." + std::to_string(hi) + " " + unit_name + ", got " + std::to_string(v);
}

std::string validate_link(const std::string& dir, const LinkOptions& l) {
  for (const auto& e : {check_range(dir + ".delay_ms", l.delay_ms, 0, kMaxDelayMs, "ms"),
                        check_range(dir + ".jitter_ms", l.jitter_ms, 0, kMaxDelayMs, "ms"),
                        check_range(dir + ".rate_bytes_s", l.rate_bytes_s, 0, kMaxRateBytesS, "bytes/s (0: unlimited)"),
                        check_range(dir + ".stall_every_ms", l.stall_every_ms, 0, kMaxDelayMs, "ms (0: no periodic stalls)"),
                        check_range(dir + ".stall_ms", l.stall_ms, 0, kMaxDelayMs, "ms")})
    if (!e.empty()) return e;
  if (l.stall_every_ms > 0 && l.stall_ms >= l.stall_every_ms)
    return dir + ".stall_ms: expected less than stall_every_ms (" + std::to_string(l.stall_every_ms) +
           " ms; a stall that long never ends), got " + std::to_string(l.stall_ms);
  return {};
}

}  // namespace

std::string validate(const Options& o) {
  if (o.listen_host.empty()) return "listen host: expected an IP address or localhost, got ''";
  if (o.target_host.empty()) return "target host: expected a host name or address, got ''";
  if (o.target_port == 0) return "target port: expected 1..65535, got 0";
  if (auto e = validate_link("up", o.up); !e.empty()) return e;
  if (auto e = validate_link("down", o.down); !e.empty()) return e;
  if (auto e = check_range("drop.after_ms", o.drop.after_ms, 0, kMaxDropAfterMs, "ms (0: never)"); !e.empty()) return e;
  if (auto e = check_range("drop.after_bytes", o.drop.after_bytes, 0, std::numeric_limits<std::int64_t>::max(), "bytes (0: never)"); !e.empty())
    return e;
  if (!(o.drop.per_second >= 0.0 && o.drop.per_second <= 1.0))  // NaN fails too
    return "drop.per_second: expected a probability 0..1, got " + std::to_string(o.drop.per_second);
  if (auto e = check_range("max_held_bytes", o.max_held_bytes, 1, kMaxHeldBytes, "bytes"); !e.empty()) return e;
  if (auto e = check_range("read_chunk_bytes", o.read_chunk_bytes, 1, kMaxReadChunkBytes, "bytes"); !e.empty()) return e;
  return {};
}

std::string to_json(const Stats& s) {
  const nlohmann::ordered_json j = {{"connections", s.connections},
                                    {"connections_total", s.connections_total},
                                    {"connect_failures", s.connect_failures},
                                    {"drops", s.drops},
                                    {"bytes_up", s.bytes_up},
                                    {"bytes_down", s.bytes_down},
                                    {"chunks_up", s.chunks_up},
                                    {"chunks_down", s.chunks_down},
                                    {"held_bytes", s.held_bytes},
                                    {"max_held_bytes", s.max_held_bytes}};
  return j.dump();
}

void parse_host_port(std::string_view text, std::string_view what, std::string& host, unsigned short& port) {
  const auto bad = [&] {
    return std::invalid_argument(std::string(what) + ": expected HOST:PORT (e.g. 127.0.0.1:8080, [::1]:8080), got '" +
                                 std::string(text) + "'");
  };
  const auto colon = text.rfind(':');
  if (colon == std::string_view::npos || colon == 0 || colon + 1 == text.size()) throw bad();
  std::string_view h = text.substr(0, colon);
  if (h.front() == '[') {
    if (h.size() < 3 || h.back() != ']') throw bad();
    h = h.substr(1, h.size() - 2);
  } else if (h.find(':') != std::string_view::npos) {
    throw bad();  // a bare IPv6 address: which colon starts the port?
  }
  const std::string_view p = text.substr(colon + 1);
  unsigned int v = 0;
  const auto [end, ec] = std::from_chars(p.data(), p.data() + p.size(), v);
  if (ec != std::errc() || end != p.data() + p.size() || v > 65535)
    throw std::invalid_argument(std::string(what) + ": expected a port 0..65535 after the last ':', got '" + std::string(p) + "'");
  host = std::string(h);
  port = static_cast<unsigned short>(v);
}

// ---------------------------------------------------------------------------------------------

class Connection;

struct Proxy::Impl {
  explicit Impl(Options o) : fixed(std::move(o)), opt(fixed), acceptor(ioc) {}

  // Fixed at start (no lock): listen/target/seed/limits.
  const Options fixed;
  mutable std::mutex mu;
  Options opt;                          // mu: the impairments now
  Clock::time_point manual_until{};     // mu: stall_for's end
  Clock::time_point epoch_ = Clock::now();

  net::io_context ioc{1};
  tcp::acceptor acceptor;
  tcp::resolver::results_type targets;
  std::optional<net::executor_work_guard<net::io_context::executor_type>> guard;
  net::steady_timer accept_backoff{ioc};
  std::thread thread;
  unsigned short port = 0;     // set before the io thread starts, then read-only
  std::string listen_address;  // likewise
  bool stopping = false;  // io thread
  std::map<std::uint64_t, std::shared_ptr<Connection>> conns;  // io thread: the open connections

  // One token bucket a direction, shared by every connection (io thread).
  struct Bucket {
    double tokens = 0;
    Clock::time_point last{};
  } buckets[2];

  std::atomic<std::uint64_t> c_open{0}, c_total{0}, c_connect_failures{0}, c_drops{0};
  std::atomic<std::uint64_t> c_bytes[2]{}, c_chunks[2]{}, c_held{0}, c_max_held{0};

  LinkOptions link(int d) const {
    std::lock_guard lk(mu);
    return d == kUp ? opt.up : opt.down;
  }
  DropOptions drop() const {
    std::lock_guard lk(mu);
    return opt.drop;
  }
  // The earliest time at or after `t` that direction d may deliver: after stall_for's end and
  // outside the periodic stalls.
  Clock::time_point gate(int d, Clock::time_point t) const {
    std::lock_guard lk(mu);
    t = std::max(t, manual_until);
    return after_periodic_stall(d == kUp ? opt.up : opt.down, epoch_, t);
  }
  // Up to `remaining` bytes direction d may write now under its rate cap (`rate` > 0), or 0 and
  // how long to wait. Waits for a quarter of the bucket (or the whole rest of the chunk), so a
  // fast link is written in a few large pieces rather than byte by byte.
  std::size_t take_tokens(int d, std::int64_t rate, Clock::time_point now, std::size_t remaining, microseconds& wait) {
    Bucket& b = buckets[d];
    const double r = static_cast<double>(rate);
    const double cap = std::max(1.0, r / 20.0);  // 50 ms of the rate may go out at once
    if (b.last == Clock::time_point{})
      b.tokens = cap;
    else
      b.tokens = std::min(cap, b.tokens + std::chrono::duration<double>(now - b.last).count() * r);
    b.last = now;
    const double want = std::min(static_cast<double>(remaining), std::max(1.0, cap / 4.0));
    if (b.tokens < want) {
      wait = microseconds(static_cast<std::int64_t>(std::ceil((want - b.tokens) / r * 1e6)) + 1);
      return 0;
    }
    const auto n = std::min(remaining, static_cast<std::size_t>(std::floor(b.tokens)));
    b.tokens -= static_cast<double>(n);
    return n;
  }
  void note_held(std::int64_t pipe_held) {
    const auto h = static_cast<std::uint64_t>(pipe_held);
    if (h > c_max_held.load()) c_max_held = h;  // only the io thread writes it
  }

  void accept();
  void kick_all();
  void abort_all(bool counted);
};

// One accepted connection: the client socket, its upstream socket, two pipes.
class Connection : public std::enable_shared_from_this<Connection> {
 public:
  Connection(Proxy::Impl& p, tcp::socket client, std::uint64_t index)
      : p_(p), client_(std::move(client)), server_(p.ioc), up_(p.ioc), down_(p.ioc), life_(p.ioc), tick_(p.ioc), id_(index),
        drop_rng_(stream_seed(p.fixed.seed, index, 2)) {
    up_.from = &client_;
    up_.to = &server_;
    down_.from = &server_;
    down_.to = &client_;
    up_.rng.seed(stream_seed(p.fixed.seed, index, kUp));
    down_.rng.seed(stream_seed(p.fixed.seed, index, kDown));
    up_.buf.resize(static_cast<std::size_t>(p.fixed.read_chunk_bytes));
    down_.buf.resize(static_cast<std::size_t>(p.fixed.read_chunk_bytes));
  }

  void start() {
    accepted_ = Clock::now();
    net::async_connect(server_, p_.targets, [self = shared_from_this()](const boost::system::error_code& ec, const tcp::endpoint&) {
      if (self->closed_) return;
      if (ec) {
        ++self->p_.c_connect_failures;
        self->abort(false);
        return;
      }
      boost::system::error_code ignored;
      // The proxy's own writes must not wait for Nagle: the delays are the ones it was told.
      self->client_.set_option(tcp::no_delay(true), ignored);
      self->server_.set_option(tcp::no_delay(true), ignored);
      self->connected_ = true;
      self->arm_life();
      self->arm_tick(1);
      self->read(kUp);
      self->read(kDown);
    });
  }

  // Both sides closed at once with SO_LINGER {on, 0}: close() then sends RST, not FIN, and
  // discards what the kernel still held to send (docs/netem.md "Drops").
  void abort(bool counted_drop) {
    if (closed_) return;
    if (counted_drop) ++p_.c_drops;
    boost::system::error_code ignored;
    for (tcp::socket* s : {&client_, &server_}) {
      if (!s->is_open()) continue;
      s->set_option(net::socket_base::linger(true, 0), ignored);
      s->close(ignored);
    }
    close_common();
  }

  // Re-evaluate every wait (new options, a new stall, a shorter stall).
  void kick() {
    for (Pipe* pp : {&up_, &down_})
      if (pp->waiting) pp->timer.cancel();
    if (connected_) arm_life();
  }

 private:
  struct Chunk {
    std::vector<std::uint8_t> bytes;
    Clock::time_point due;
  };
  struct Pipe {
    explicit Pipe(net::io_context& ioc) : timer(ioc) {}
    tcp::socket* from = nullptr;
    tcp::socket* to = nullptr;
    std::vector<std::uint8_t> buf;
    std::deque<Chunk> queue;
    std::size_t front_offset = 0;  // bytes of queue.front() already written
    std::int64_t held = 0;         // bytes read, not yet written
    bool reading = false, writing = false, waiting = false, eof = false, shut = false;
    Clock::time_point last_due{};
    net::steady_timer timer;
    std::mt19937_64 rng;
  };
  Pipe& pipe(int d) { return d == kUp ? up_ : down_; }

  void close_common() {
    closed_ = true;
    life_.cancel();
    tick_.cancel();
    for (Pipe* pp : {&up_, &down_}) {
      pp->timer.cancel();
      p_.c_held -= static_cast<std::uint64_t>(pp->held);
      pp->held = 0;
      pp->queue.clear();
    }
    --p_.c_open;
    [[maybe_unused]] auto self = shared_from_this();  // erase() must not destroy *this under our feet
    p_.conns.erase(id_);
  }

  void arm_life() {
    const auto after = p_.drop().after_ms;
    if (after <= 0) {
      life_.cancel();
      return;
    }
    life_.expires_at(accepted_ + milliseconds(after));
    life_.async_wait([self = shared_from_this()](const boost::system::error_code& ec) {
      if (!ec && !self->closed_) self->abort(true);
    });
  }

  // The per-second drop draw: one draw at each whole second after accept, whatever the
  // probability, so a seed's draws line up with the same seconds however it is changed.
  void arm_tick(std::int64_t second) {
    tick_.expires_at(accepted_ + std::chrono::seconds(second));
    tick_.async_wait([self = shared_from_this(), second](const boost::system::error_code& ec) {
      if (ec || self->closed_) return;
      if (unit(self->drop_rng_) < self->p_.drop().per_second) {
        self->abort(true);
        return;
      }
      self->arm_tick(second + 1);
    });
  }

  void read(int d) {
    Pipe& pp = pipe(d);
    if (closed_ || pp.reading || pp.eof) return;
    const std::int64_t space = p_.fixed.max_held_bytes - pp.held;
    if (space <= 0) return;  // back-pressure: the write completion that frees room reads again
    const auto n = static_cast<std::size_t>(std::min<std::int64_t>(space, p_.fixed.read_chunk_bytes));
    pp.reading = true;
    pp.from->async_read_some(net::buffer(pp.buf.data(), n), [self = shared_from_this(), d](const boost::system::error_code& ec, std::size_t got) {
      Pipe& q = self->pipe(d);
      q.reading = false;
      if (self->closed_) return;
      if (ec == net::error::eof) {
        q.eof = true;
        self->pump(d);
        return;
      }
      if (ec) {
        self->abort(false);
        return;
      }
      const auto now = Clock::now();
      const LinkOptions l = self->p_.link(d);
      const auto jitter = jitter_sample(q.rng, l.jitter_ms);
      const auto due = std::max(q.last_due, now + milliseconds(l.delay_ms) + jitter);
      q.last_due = due;
      q.queue.push_back({std::vector<std::uint8_t>(q.buf.begin(), q.buf.begin() + static_cast<std::ptrdiff_t>(got)), due});
      q.held += static_cast<std::int64_t>(got);
      self->p_.c_held += got;
      ++self->p_.c_chunks[d];
      self->p_.note_held(q.held);
      self->pump(d);
      self->read(d);
    });
  }

  void wait_until(int d, Clock::time_point t) {
    Pipe& pp = pipe(d);
    pp.waiting = true;
    pp.timer.expires_at(t);
    pp.timer.async_wait([self = shared_from_this(), d](const boost::system::error_code&) {
      self->pipe(d).waiting = false;  // cancelled (kick) or expired: either way look again
      if (!self->closed_) self->pump(d);
    });
  }

  void pump(int d) {
    Pipe& pp = pipe(d);
    if (closed_ || pp.writing || pp.waiting) return;
    if (pp.queue.empty()) {
      if (pp.eof && !pp.shut) {  // the source half-closed and all it sent is delivered: pass the FIN on
        boost::system::error_code ignored;
        pp.to->shutdown(tcp::socket::shutdown_send, ignored);
        pp.shut = true;
        maybe_finish();
      }
      return;
    }
    const auto now = Clock::now();
    Chunk& c = pp.queue.front();
    if (const auto ready = p_.gate(d, c.due); ready > now) {
      wait_until(d, ready);
      return;
    }
    std::size_t n = c.bytes.size() - pp.front_offset;
    if (const auto rate = p_.link(d).rate_bytes_s; rate > 0) {
      microseconds wait{0};
      n = p_.take_tokens(d, rate, now, n, wait);
      if (n == 0) {
        wait_until(d, now + wait);
        return;
      }
    }
    if (const auto after = p_.drop().after_bytes; after > 0) {
      const std::int64_t left = after - committed_;
      if (left <= 0) {  // the other direction's write in flight takes the last bytes; its completion drops
        if (delivered_ >= after) abort(true);
        return;
      }
      n = std::min<std::size_t>(n, static_cast<std::size_t>(left));
    }
    committed_ += static_cast<std::int64_t>(n);
    pp.writing = true;
    net::async_write(*pp.to, net::buffer(c.bytes.data() + pp.front_offset, n),
                     [self = shared_from_this(), d](const boost::system::error_code& ec, std::size_t written) {
                       Pipe& q = self->pipe(d);
                       q.writing = false;
                       if (self->closed_) return;
                       if (ec) {
                         self->abort(false);
                         return;
                       }
                       q.front_offset += written;
                       q.held -= static_cast<std::int64_t>(written);
                       self->p_.c_held -= written;
                       self->p_.c_bytes[d] += written;
                       self->delivered_ += static_cast<std::int64_t>(written);
                       if (q.front_offset == q.queue.front().bytes.size()) {
                         q.queue.pop_front();
                         q.front_offset = 0;
                       }
                       if (const auto after = self->p_.drop().after_bytes; after > 0 && self->delivered_ >= after) {
                         self->abort(true);
                         return;
                       }
                       self->read(d);  // room again, if back-pressure had stopped it
                       self->pump(d);
                     });
  }

  // Both directions half-closed and drained: an orderly close.
  void maybe_finish() {
    if (!(up_.shut && down_.shut)) return;
    boost::system::error_code ignored;
    client_.close(ignored);
    server_.close(ignored);
    close_common();
  }

  Proxy::Impl& p_;
  tcp::socket client_, server_;
  Pipe up_, down_;
  net::steady_timer life_, tick_;
  std::uint64_t id_;
  std::mt19937_64 drop_rng_;
  Clock::time_point accepted_{};
  std::int64_t committed_ = 0;  // bytes handed to writes, both directions (drop.after_bytes)
  std::int64_t delivered_ = 0;  // bytes written, both directions
  bool connected_ = false, closed_ = false;
};

void Proxy::Impl::accept() {
  acceptor.async_accept([this](const boost::system::error_code& ec, tcp::socket s) {
    if (stopping) return;
    if (ec) {
      accept_backoff.expires_after(kAcceptBackoff);
      accept_backoff.async_wait([this](const boost::system::error_code& e) {
        if (!e && !stopping) accept();
      });
      return;
    }
    const std::uint64_t index = c_total++;
    ++c_open;
    auto c = std::make_shared<Connection>(*this, std::move(s), index);
    conns.emplace(index, c);
    c->start();
    accept();
  });
}

void Proxy::Impl::kick_all() {
  for (auto& [id, c] : conns) c->kick();
}

void Proxy::Impl::abort_all(bool counted) {
  const auto copy = conns;  // abort() erases from conns
  for (auto& [id, c] : copy) c->abort(counted);
}

// ---------------------------------------------------------------------------------------------

Proxy::Proxy(Options opt) {
  if (auto e = validate(opt); !e.empty()) throw std::invalid_argument(e);
  impl_ = std::make_shared<Impl>(std::move(opt));
  Impl& p = *impl_;
  boost::system::error_code ec;
  const auto addr = net::ip::make_address(p.fixed.listen_host == "localhost" ? "127.0.0.1" : p.fixed.listen_host, ec);
  if (ec) throw std::invalid_argument("listen host: expected an IP address or localhost, got '" + p.fixed.listen_host + "'");
  tcp::resolver resolver(p.ioc);
  p.targets = resolver.resolve(p.fixed.target_host, std::to_string(p.fixed.target_port), ec);
  if (ec || p.targets.empty())
    throw std::runtime_error("cannot resolve target " + p.fixed.target_host + ":" + std::to_string(p.fixed.target_port) + ": " + ec.message());
  const tcp::endpoint ep(addr, p.fixed.listen_port);
  p.acceptor.open(ep.protocol(), ec);
  if (!ec) p.acceptor.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) p.acceptor.bind(ep, ec);
  if (!ec) p.acceptor.listen(net::socket_base::max_listen_connections, ec);
  if (ec)
    throw std::runtime_error("cannot listen on " + p.fixed.listen_host + ":" + std::to_string(p.fixed.listen_port) + ": " + ec.message());
  const auto bound = p.acceptor.local_endpoint();
  p.port = bound.port();
  p.listen_address = (bound.address().is_v6() ? "[" + bound.address().to_string() + "]" : bound.address().to_string()) + ":" +
                     std::to_string(p.port);
  p.epoch_ = Clock::now();
  p.guard.emplace(p.ioc.get_executor());
  p.accept();
  p.thread = std::thread([&p] { p.ioc.run(); });
}

Proxy::~Proxy() { stop(); }

void Proxy::stop() {
  Impl& p = *impl_;
  if (!p.thread.joinable()) return;
  // Everything cancelled on the io thread; every handler then sees closed/stopping and ends,
  // so run() returns by itself once the guard is gone.
  net::post(p.ioc, [&p] {
    p.stopping = true;
    boost::system::error_code ignored;
    p.acceptor.close(ignored);
    p.accept_backoff.cancel();
    p.abort_all(false);
    p.guard.reset();
  });
  p.thread.join();
}

unsigned short Proxy::port() const { return impl_->port; }

std::string Proxy::listen_address() const { return impl_->listen_address; }

std::chrono::steady_clock::time_point Proxy::epoch() const { return impl_->epoch_; }

void Proxy::set_options(const Options& in) {
  Impl& p = *impl_;
  Options o = p.fixed;
  o.up = in.up;
  o.down = in.down;
  o.drop = in.drop;
  if (auto e = validate(o); !e.empty()) throw std::invalid_argument(e);
  {
    std::lock_guard lk(p.mu);
    p.opt = o;
  }
  net::post(p.ioc, [&p] { p.kick_all(); });
}

Options Proxy::options() const {
  std::lock_guard lk(impl_->mu);
  return impl_->opt;
}

void Proxy::stall_for(std::chrono::milliseconds d) {
  Impl& p = *impl_;
  {
    std::lock_guard lk(p.mu);
    p.manual_until = std::max(p.manual_until, Clock::now() + d);
  }
  net::post(p.ioc, [&p] { p.kick_all(); });
}

void Proxy::drop_all() {
  Impl& p = *impl_;
  if (!p.thread.joinable()) return;
  std::promise<void> done;
  auto f = done.get_future();
  net::post(p.ioc, [&p, &done] {
    p.abort_all(true);
    done.set_value();
  });
  f.wait();
}

Stats Proxy::stats() const {
  const Impl& p = *impl_;
  Stats s;
  s.connections = p.c_open;
  s.connections_total = p.c_total;
  s.connect_failures = p.c_connect_failures;
  s.drops = p.c_drops;
  s.bytes_up = p.c_bytes[kUp];
  s.bytes_down = p.c_bytes[kDown];
  s.chunks_up = p.c_chunks[kUp];
  s.chunks_down = p.c_chunks[kDown];
  s.held_bytes = p.c_held;
  s.max_held_bytes = p.c_max_held;
  return s;
}

// ---------------------------------------------------------------------------------------------
// stdin commands

namespace {

constexpr const char* kCommands = "set KEY=VALUE..., stall MS, drop, stats or quit";
constexpr const char* kSetKeys =
    "delay_ms, jitter_ms, rate_bytes_s, stall_every_ms, stall_ms (both directions; up_ or down_ in front for one), "
    "drop_after_ms, drop_after_bytes, drop_per_s";

std::vector<std::string_view> words(std::string_view line) {
  std::vector<std::string_view> w;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    const std::size_t start = i;
    while (i < line.size() && !std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    if (i > start) w.push_back(line.substr(start, i - start));
  }
  return w;
}

// An integer lo..hi, whole text; nullopt otherwise.
std::optional<std::int64_t> parse_int(std::string_view t, std::int64_t lo, std::int64_t hi) {
  std::int64_t v = 0;
  const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
  if (t.empty() || ec != std::errc() || end != t.data() + t.size() || v < lo || v > hi) return std::nullopt;
  return v;
}

// KEY=VALUE applied to `o`; "" or what was wrong.
std::string apply_setting(Options& o, std::string_view kv) {
  const auto eq = kv.find('=');
  if (eq == std::string_view::npos || eq == 0)
    return "set: expected KEY=VALUE with KEY one of " + std::string(kSetKeys) + ", got '" + std::string(kv) + "'";
  const std::string_view key = kv.substr(0, eq), value = kv.substr(eq + 1);
  const auto bad_value = [&](const std::string& expected) {
    return "set: " + std::string(key) + " expects " + expected + ", got '" + std::string(value) + "'";
  };
  if (key == "drop_per_s") {
    double v = 0;
    const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), v);
    if (value.empty() || ec != std::errc() || end != value.data() + value.size() || !(v >= 0.0 && v <= 1.0))
      return bad_value("a probability 0..1");
    o.drop.per_second = v;
    return {};
  }
  if (key == "drop_after_ms" || key == "drop_after_bytes") {
    const auto v = parse_int(value, 0, key == "drop_after_ms" ? kMaxDropAfterMs : std::numeric_limits<std::int64_t>::max());
    if (!v) return bad_value(key == "drop_after_ms" ? "an integer 0.. ms (0: never)" : "an integer 0.. bytes (0: never)");
    (key == "drop_after_ms" ? o.drop.after_ms : o.drop.after_bytes) = *v;
    return {};
  }
  std::vector<LinkOptions*> dirs{&o.up, &o.down};
  std::string_view field = key;
  if (field.substr(0, 3) == "up_") {
    dirs = {&o.up};
    field.remove_prefix(3);
  } else if (field.substr(0, 5) == "down_") {
    dirs = {&o.down};
    field.remove_prefix(5);
  }
  std::int64_t LinkOptions::*member = nullptr;
  std::int64_t hi = kMaxDelayMs;
  std::string unit_name = "ms";
  if (field == "delay_ms") member = &LinkOptions::delay_ms;
  else if (field == "jitter_ms") member = &LinkOptions::jitter_ms;
  else if (field == "stall_every_ms") member = &LinkOptions::stall_every_ms;
  else if (field == "stall_ms") member = &LinkOptions::stall_ms;
  else if (field == "rate_bytes_s") {
    member = &LinkOptions::rate_bytes_s;
    hi = kMaxRateBytesS;
    unit_name = "bytes/s";
  }
  if (member == nullptr) return "set: unknown key '" + std::string(key) + "' (expected one of " + kSetKeys + ")";
  const auto v = parse_int(value, 0, hi);
  if (!v) return bad_value("an integer 0.." + std::to_string(hi) + " " + unit_name);
  for (LinkOptions* l : dirs) l->*member = *v;
  return {};
}

}  // namespace

LineResult run_line(Proxy& proxy, std::string_view line) {
  LineResult r;
  const auto w = words(line);
  if (w.empty() || w[0].front() == '#') return r;
  const std::string_view cmd = w[0];
  const auto arity = [&](std::size_t n, const std::string& usage) {
    if (w.size() == n + 1) return true;
    r.error = std::string(cmd) + ": expected '" + usage + "', got '" + std::string(line) + "'";
    return false;
  };
  if (cmd == "set") {
    if (w.size() < 2) {
      r.error = "set: expected at least one KEY=VALUE (KEY one of " + std::string(kSetKeys) + "), got '" + std::string(line) + "'";
      return r;
    }
    Options o = proxy.options();
    for (std::size_t i = 1; i < w.size(); ++i)
      if (r.error = apply_setting(o, w[i]); !r.error.empty()) return r;
    if (auto e = validate(o); !e.empty()) {
      r.error = "set: " + e;
      return r;
    }
    proxy.set_options(o);
  } else if (cmd == "stall") {
    if (!arity(1, "stall MS")) return r;
    const auto ms = parse_int(w[1], 0, kMaxDelayMs);
    if (!ms) {
      r.error = "stall: expected a duration 0.." + std::to_string(kMaxDelayMs) + " ms, got '" + std::string(w[1]) + "'";
      return r;
    }
    proxy.stall_for(milliseconds(*ms));
  } else if (cmd == "drop") {
    if (!arity(0, "drop")) return r;
    proxy.drop_all();
  } else if (cmd == "stats") {
    if (!arity(0, "stats")) return r;
    r.out = to_json(proxy.stats());
  } else if (cmd == "quit") {
    if (!arity(0, "quit")) return r;
    r.quit = true;
  } else {
    r.error = "unknown command '" + std::string(cmd) + "' (expected " + kCommands + ")";
  }
  return r;
}

}  // namespace telearm::netem
