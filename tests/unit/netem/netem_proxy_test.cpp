// netem_proxy_test.cpp — the netem proxy (tests/tools/netem, docs/netem.md) over real loopback
// sockets. The far side is a server of this file's own (an echo server or a sink that stamps
// every read); the checks compare with what the test itself sent and when: the bytes (seeded
// random payloads), the clock (8-byte records stamped before they are sent). Lower bounds on
// time are strict (a byte may never come early), upper bounds loose (the machine is busy); every
// wait is on a condition with a deadline. The CLI cases run telearm-netem as a child process.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "netem_proxy.hpp"

namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;
namespace netem = telearm::netem;

double ms_between(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

std::string random_bytes(std::size_t n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::string s(n, '\0');
  for (auto& c : s) c = static_cast<char>(rng() & 0xFF);
  return s;
}

// ---------------------------------------------------------------------------------------------
// Plain blocking loopback sockets with poll deadlines.

enum class End { open, eof, reset };

int connect_loopback(unsigned short port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (fd < 0 || ::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
    throw std::runtime_error(std::string("connect to 127.0.0.1:") + std::to_string(port) + ": " + std::strerror(errno));
  return fd;
}

bool send_all(int fd, const char* p, std::size_t n) {
  while (n > 0) {
    const ssize_t w = ::send(fd, p, n, MSG_NOSIGNAL);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    p += w;
    n -= static_cast<std::size_t>(w);
  }
  return true;
}

struct ReadResult {
  std::string bytes;
  End end = End::open;
};

// Reads until `want` bytes came, the peer closed or reset, or the deadline passed.
ReadResult read_for(int fd, std::size_t want, milliseconds deadline) {
  ReadResult r;
  const auto end = Clock::now() + deadline;
  while (r.bytes.size() < want) {
    const auto left = std::chrono::duration_cast<milliseconds>(end - Clock::now()).count();
    if (left <= 0) break;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left)) <= 0) continue;
    char b[65536];
    const ssize_t n = ::recv(fd, b, std::min(sizeof b, want - r.bytes.size()), 0);
    if (n == 0) {
      r.end = End::eof;
      break;
    }
    if (n < 0) {
      if (errno == EINTR) continue;
      r.end = End::reset;
      break;
    }
    r.bytes.append(b, static_cast<std::size_t>(n));
  }
  return r;
}

// How the peer ended the connection, waiting up to `deadline` (bytes still arriving are read and dropped).
End wait_end(int fd, milliseconds deadline) {
  for (;;) {
    auto r = read_for(fd, 1 << 20, deadline);
    if (r.end != End::open || r.bytes.empty()) return r.end;
  }
}

// Polls `pred` until it holds or the deadline passes (the proxy's counters have no condition
// variable to wait on; 2 ms between looks keeps a busy two-core machine free).
bool eventually(const std::function<bool()>& pred, milliseconds deadline) {
  const auto end = Clock::now() + deadline;
  while (!pred()) {
    if (Clock::now() >= end) return false;
    std::this_thread::sleep_for(2ms);
  }
  return true;
}

// A writer thread that is always joined: a failed ASSERT leaves the test with the socket shut
// down, which ends a send() blocked on a full link, rather than with std::terminate.
class Writer {
 public:
  Writer(int fd, const std::string& bytes) : fd_(fd), t_([fd, &bytes] { send_all(fd, bytes.data(), bytes.size()); }) {}
  ~Writer() { join(); }
  void join() {
    if (!t_.joinable()) return;
    if (!done_) {
      ::shutdown(fd_, SHUT_RDWR);
    }
    t_.join();
  }
  void finish() {  // join, letting the writer finish on its own
    done_ = true;
    t_.join();
  }

 private:
  int fd_;
  bool done_ = false;
  std::thread t_;
};

class Fd {
 public:
  explicit Fd(int fd) : fd_(fd) {}
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int get() const { return fd_; }

 private:
  int fd_;
};

// ---------------------------------------------------------------------------------------------
// The far side: accepts any number of connections, a thread each; an echo server sends every
// read back, a sink keeps it. Both stamp every read and note how each connection ended.

class TestServer {
 public:
  enum class Mode { echo, sink };
  struct Read {
    Clock::time_point at;
    std::size_t bytes;
  };
  struct Conn {
    std::vector<Read> reads;
    std::string all;
    End end = End::open;
  };

  explicit TestServer(Mode m) : mode_(m) {
    listen_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::bind(listen_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(listen_, 64) != 0)
      throw std::runtime_error("test server: listen failed");
    socklen_t len = sizeof a;
    ::getsockname(listen_, reinterpret_cast<sockaddr*>(&a), &len);
    port_ = ntohs(a.sin_port);
    acceptor_ = std::thread([this] { accept_loop(); });
  }
  ~TestServer() {
    stop_ = true;
    acceptor_.join();
    {
      std::lock_guard lk(mu_);
      for (int fd : fds_) ::shutdown(fd, SHUT_RDWR);  // unblocks an echo send()
    }
    for (auto& t : threads_) t.join();
    for (int fd : fds_) ::close(fd);
    ::close(listen_);
  }
  unsigned short port() const { return port_; }

  std::vector<Conn> conns() const {
    std::lock_guard lk(mu_);
    return conns_;
  }
  // Waits until pred(conns) holds; false when the deadline passes first.
  bool wait(const std::function<bool(const std::vector<Conn>&)>& pred, milliseconds deadline) const {
    std::unique_lock lk(mu_);
    return cv_.wait_for(lk, deadline, [&] { return pred(conns_); });
  }

 private:
  void accept_loop() {
    while (!stop_) {
      pollfd p{listen_, POLLIN, 0};
      if (::poll(&p, 1, 20) <= 0) continue;  // 20 ms: how soon the destructor is noticed
      const int fd = ::accept4(listen_, nullptr, nullptr, SOCK_CLOEXEC);
      if (fd < 0) continue;
      std::lock_guard lk(mu_);
      const std::size_t index = conns_.size();
      conns_.emplace_back();
      fds_.push_back(fd);
      threads_.emplace_back([this, fd, index] { serve(fd, index); });
    }
  }
  void serve(int fd, std::size_t index) {
    char b[65536];
    while (!stop_) {
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, 20) <= 0) continue;
      const ssize_t n = ::recv(fd, b, sizeof b, 0);
      const auto at = Clock::now();
      if (n < 0 && errno == EINTR) continue;
      {
        std::lock_guard lk(mu_);
        Conn& c = conns_[index];
        if (n == 0) c.end = End::eof;
        else if (n < 0) c.end = End::reset;
        else {
          c.reads.push_back({at, static_cast<std::size_t>(n)});
          c.all.append(b, static_cast<std::size_t>(n));
        }
      }
      cv_.notify_all();
      if (n <= 0) {
        if (n == 0 && mode_ == Mode::echo) ::shutdown(fd, SHUT_WR);  // pass the half-close back
        return;
      }
      if (mode_ == Mode::echo && !send_all(fd, b, static_cast<std::size_t>(n))) return;
    }
  }

  Mode mode_;
  int listen_ = -1;
  unsigned short port_ = 0;
  std::atomic<bool> stop_{false};
  mutable std::mutex mu_;
  mutable std::condition_variable cv_;
  std::vector<Conn> conns_;
  std::vector<int> fds_;
  std::vector<std::thread> threads_;
  std::thread acceptor_;
};

// Time at which the sink had the whole of each `record_bytes`-sized record of connection `c`.
std::vector<Clock::time_point> record_arrivals(const TestServer::Conn& c, std::size_t record_bytes) {
  std::vector<Clock::time_point> at;
  std::size_t total = 0;
  for (const auto& r : c.reads) {
    total += r.bytes;
    while ((at.size() + 1) * record_bytes <= total) at.push_back(r.at);
  }
  return at;
}

// Sends `n` 8-byte records (their index), `gap` apart, stamping each just before its send:
// the proxy cannot have read a record before its stamp.
struct RecordSender {
  RecordSender(int fd, std::size_t n, milliseconds gap)
      : stamps(n), thread([this, fd, n, gap] {
          for (std::size_t i = 0; i < n; ++i) {
            const std::uint64_t v = i;
            stamps[i] = Clock::now();
            if (!send_all(fd, reinterpret_cast<const char*>(&v), sizeof v)) return;
            sent = i + 1;
            std::this_thread::sleep_for(gap);  // the pacing of the records, not a wait on anything
          }
        }) {}
  ~RecordSender() { thread.join(); }
  std::vector<Clock::time_point> stamps;
  std::atomic<std::size_t> sent{0};
  std::thread thread;
};

bool records_in_order(const std::string& all) {
  for (std::size_t i = 0; i + 8 <= all.size(); i += 8) {
    std::uint64_t v = 0;
    std::memcpy(&v, all.data() + i, 8);
    if (v != i / 8) return false;
  }
  return true;
}

// The jitter draws as docs/netem.md "Seeds" defines them, written out again here: splitmix64
// spreads (seed, connection index, stream) into an mt19937_64 seed; a draw is the top 53 bits
// as a fraction of jitter_ms, rounded to whole microseconds.
std::vector<double> documented_jitter_ms(std::uint64_t seed, std::uint64_t connection, std::uint64_t stream, std::int64_t jitter_ms,
                                         std::size_t n) {
  const auto splitmix = [](std::uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
  };
  std::mt19937_64 rng(splitmix(splitmix(splitmix(seed) ^ connection) ^ stream));
  std::vector<double> ms;
  for (std::size_t i = 0; i < n; ++i) {
    const double u = static_cast<double>(rng() >> 11) / 9007199254740992.0;  // 2^53
    ms.push_back(static_cast<double>(std::llround(u * static_cast<double>(jitter_ms) * 1000.0)) / 1000.0);
  }
  return ms;
}

netem::Options options_to(unsigned short target_port) {
  netem::Options o;
  o.target_port = target_port;
  return o;
}

void set_link(netem::LinkOptions& l, std::int64_t delay_ms, std::int64_t jitter_ms) {
  l.delay_ms = delay_ms;
  l.jitter_ms = jitter_ms;
}

// ---------------------------------------------------------------------------------------------

TEST(NetemProxy, EchoesSeededPayloadByteIdenticalUnderJitter) {
  TestServer server(TestServer::Mode::echo);
  auto o = options_to(server.port());
  set_link(o.up, 5, 30);
  set_link(o.down, 5, 30);
  o.seed = 3;
  netem::Proxy proxy(o);
  Fd c(connect_loopback(proxy.port()));
  const std::string payload = random_bytes(512 * 1024, 7);
  std::thread writer([&] {
    std::mt19937 rng(11);  // piece sizes: many reads, so many chunks with their own jitter draws
    std::size_t at = 0;
    while (at < payload.size()) {
      const std::size_t n = std::min<std::size_t>(payload.size() - at, std::uniform_int_distribution<std::size_t>(1, 8192)(rng));
      if (!send_all(c.get(), payload.data() + at, n)) return;
      at += n;
    }
  });
  const auto back = read_for(c.get(), payload.size(), 60s);
  if (back.bytes.size() != payload.size()) ::shutdown(c.get(), SHUT_RDWR);  // a writer stuck on a full link ends
  writer.join();
  ASSERT_EQ(back.bytes.size(), payload.size());
  EXPECT_TRUE(back.bytes == payload) << "the echo differs from what was sent";
  // The proxy counts a write when its completion runs, which may be just after the bytes came.
  eventually([&] { return proxy.stats().bytes_down == payload.size(); }, 5s);
  const auto s = proxy.stats();
  EXPECT_EQ(s.bytes_up, payload.size());
  EXPECT_EQ(s.bytes_down, payload.size());
  EXPECT_GT(s.chunks_up, 1u);
  EXPECT_GT(s.chunks_down, 1u);
}

TEST(NetemProxy, NoRecordArrivesBeforeItsDelay) {
  TestServer sink(TestServer::Mode::sink);
  auto o = options_to(sink.port());
  set_link(o.up, 150, 40);
  netem::Proxy proxy(o);
  Fd c(connect_loopback(proxy.port()));
  constexpr std::size_t kRecords = 40;
  {
    RecordSender sender(c.get(), kRecords, 15ms);
    ASSERT_TRUE(sink.wait([](const auto& v) { return !v.empty() && v[0].all.size() == kRecords * 8; }, 30s));
    const auto conn = sink.conns()[0];
    EXPECT_TRUE(records_in_order(conn.all));
    const auto at = record_arrivals(conn, 8);
    ASSERT_EQ(at.size(), kRecords);
    double max_ms = 0;
    for (std::size_t i = 0; i < kRecords; ++i) {
      const double d = ms_between(sender.stamps[i], at[i]);
      EXPECT_GE(d, 150.0) << "record " << i << " came " << d << " ms after it was sent, before the 150 ms delay";
      max_ms = std::max(max_ms, d);
    }
    EXPECT_LT(max_ms, 150.0 + 40.0 + 3000.0);  // loose: the machine is busy
    // 15 ms apart, each record is normally one read, so one chunk with its own draw: then record
    // i waits at least 150 ms plus draw i of the seed's up stream, computed here from the
    // derivation docs/netem.md gives. (A busy machine may merge two records into one read.)
    if (proxy.stats().chunks_up == kRecords) {
      const auto jitter = documented_jitter_ms(o.seed, 0, 0, 40, kRecords);
      std::size_t above_10ms = 0;
      for (std::size_t i = 0; i < kRecords; ++i) {
        EXPECT_GE(ms_between(sender.stamps[i], at[i]), 150.0 + jitter[i]) << "record " << i << ": its jitter draw was " << jitter[i] << " ms";
        above_10ms += jitter[i] > 10.0;
      }
      EXPECT_GE(above_10ms, 10u) << "the draws are not spread over [0, 40] ms";
    } else {
      std::cerr << "reads merged records (" << proxy.stats().chunks_up << " chunks for " << kRecords << " records): jitter draws not checked\n";
    }
  }
}

TEST(NetemProxy, StallForHoldsEverythingSentDuringIt) {
  TestServer sink(TestServer::Mode::sink);
  netem::Proxy proxy(options_to(sink.port()));
  Fd c(connect_loopback(proxy.port()));
  constexpr std::size_t kRecords = 60;
  RecordSender sender(c.get(), kRecords, 10ms);
  ASSERT_TRUE(sink.wait([](const auto& v) { return !v.empty() && v[0].all.size() >= 5 * 8; }, 10s));
  const auto t0 = Clock::now();
  proxy.stall_for(300ms);
  const auto t1 = Clock::now();
  ASSERT_TRUE(sink.wait([](const auto& v) { return v[0].all.size() == kRecords * 8; }, 30s));
  const auto conn = sink.conns()[0];
  EXPECT_TRUE(records_in_order(conn.all));
  const auto at = record_arrivals(conn, 8);
  std::size_t held = 0;
  for (std::size_t i = 0; i < kRecords; ++i) {
    // Records sent once stall_for returned and before its end must wait for the end.
    if (sender.stamps[i] < t1 || sender.stamps[i] >= t0 + 300ms) continue;
    ++held;
    EXPECT_GE(ms_between(t0, at[i]), 300.0) << "record " << i << " was delivered inside the stall";
  }
  EXPECT_GE(held, 10u) << "too few records fell inside the stall to show anything";
}

TEST(NetemProxy, PeriodicStallsHoldDelivery) {
  TestServer sink(TestServer::Mode::sink);
  auto o = options_to(sink.port());
  o.up.stall_every_ms = 400;
  o.up.stall_ms = 200;
  netem::Proxy proxy(o);
  Fd c(connect_loopback(proxy.port()));
  constexpr std::size_t kRecords = 150;
  RecordSender sender(c.get(), kRecords, 10ms);
  ASSERT_TRUE(sink.wait([](const auto& v) { return !v.empty() && v[0].all.size() == kRecords * 8; }, 30s));
  const auto conn = sink.conns()[0];
  EXPECT_TRUE(records_in_order(conn.all));
  const auto at = record_arrivals(conn, 8);
  std::size_t in_stall = 0;
  for (std::size_t i = 0; i < kRecords; ++i) {
    const auto since = sender.stamps[i] - proxy.epoch();
    const auto k = since / 400ms;
    if (k < 1) continue;
    const auto start = proxy.epoch() + k * 400ms;
    if (sender.stamps[i] >= start + 200ms) continue;
    ++in_stall;
    EXPECT_GE(ms_between(start, at[i]), 200.0) << "record " << i << " sent during stall " << k << " came before its end";
  }
  EXPECT_GE(in_stall, 20u) << "too few records fell inside stalls to show anything";
}

TEST(NetemProxy, RateCapIsSharedAndBoundsThroughput) {
  TestServer sink(TestServer::Mode::sink);
  auto o = options_to(sink.port());
  o.up.rate_bytes_s = 200000;
  netem::Proxy proxy(o);
  constexpr std::size_t kEach = 250000;  // two connections: 500 kB through one 200 kB/s link
  const std::string a = random_bytes(kEach, 21), b = random_bytes(kEach, 22);
  Fd ca(connect_loopback(proxy.port()));
  Fd cb(connect_loopback(proxy.port()));
  const auto t0 = Clock::now();
  std::thread wa([&] { send_all(ca.get(), a.data(), a.size()); });
  std::thread wb([&] { send_all(cb.get(), b.data(), b.size()); });
  const bool all = sink.wait(
      [](const auto& v) { return v.size() == 2 && v[0].all.size() == kEach && v[1].all.size() == kEach; }, 60s);
  const auto t1 = Clock::now();
  wa.join();
  wb.join();
  ASSERT_TRUE(all);
  const auto conns = sink.conns();
  EXPECT_TRUE((conns[0].all == a && conns[1].all == b) || (conns[0].all == b && conns[1].all == a));
  // The bucket starts full (50 ms of the rate, 10 kB): the rest needs (500 kB - 10 kB) / 200 kB/s.
  const double s = ms_between(t0, t1) / 1000.0;
  EXPECT_GE(s, 2.45) << "500 kB took " << s << " s: faster than 200 kB/s";
  EXPECT_LT(s, 20.0);
}

TEST(NetemProxy, DropAllResetsBothSides) {
  TestServer sink(TestServer::Mode::sink);
  netem::Proxy proxy(options_to(sink.port()));
  Fd c(connect_loopback(proxy.port()));
  ASSERT_TRUE(send_all(c.get(), "x", 1));
  ASSERT_TRUE(sink.wait([](const auto& v) { return !v.empty() && v[0].all == "x"; }, 10s));
  proxy.drop_all();
  EXPECT_EQ(wait_end(c.get(), 10s), End::reset) << "the client side was not reset";
  EXPECT_TRUE(sink.wait([](const auto& v) { return v[0].end == End::reset; }, 10s)) << "the server side was not reset";
  const auto s = proxy.stats();
  EXPECT_EQ(s.drops, 1u);
  EXPECT_EQ(s.connections, 0u);
}

TEST(NetemProxy, DropAfterBytesDeliversAtMostThatMany) {
  TestServer sink(TestServer::Mode::sink);
  auto o = options_to(sink.port());
  o.drop.after_bytes = 1000;
  netem::Proxy proxy(o);
  Fd c(connect_loopback(proxy.port()));
  const std::string payload = random_bytes(5000, 5);
  send_all(c.get(), payload.data(), payload.size());
  EXPECT_EQ(wait_end(c.get(), 10s), End::reset);
  ASSERT_TRUE(sink.wait([](const auto& v) { return !v.empty() && v[0].end != End::open; }, 10s));
  const auto conn = sink.conns()[0];
  EXPECT_EQ(conn.end, End::reset);
  EXPECT_LE(conn.all.size(), 1000u);
  EXPECT_EQ(conn.all, payload.substr(0, conn.all.size()));
  EXPECT_EQ(proxy.stats().bytes_up, 1000u) << "the proxy wrote a different count than drop_after_bytes";
  EXPECT_EQ(proxy.stats().drops, 1u);
}

TEST(NetemProxy, DropAfterMsCutsNoEarlier) {
  TestServer sink(TestServer::Mode::sink);
  auto o = options_to(sink.port());
  o.drop.after_ms = 300;
  netem::Proxy proxy(o);
  const auto t0 = Clock::now();
  Fd c(connect_loopback(proxy.port()));
  EXPECT_EQ(wait_end(c.get(), 10s), End::reset);
  EXPECT_GE(ms_between(t0, Clock::now()), 300.0);
  EXPECT_TRUE(sink.wait([](const auto& v) { return !v.empty() && v[0].end == End::reset; }, 10s));
}

// The per-second draws: each connection's drop second depends on the seed and its accept order
// only. Three proxies at once (seeds 9, 9, 10), six connections each, opened one by one.
TEST(NetemProxy, SeededDropDrawsRepeat) {
  TestServer sink(TestServer::Mode::sink);
  constexpr int kConns = 6;
  constexpr auto kWatch = 6500ms;
  auto run = [&](std::uint64_t seed, std::vector<int>& seconds) {
    auto o = options_to(sink.port());
    o.seed = seed;
    o.drop.per_second = 0.5;
    netem::Proxy proxy(o);
    std::vector<std::unique_ptr<Fd>> fds;
    std::vector<Clock::time_point> opened;
    for (int i = 0; i < kConns; ++i) {
      opened.push_back(Clock::now());
      fds.push_back(std::make_unique<Fd>(connect_loopback(proxy.port())));
      // accept order = connection index: one at a time
      eventually([&] { return proxy.stats().connections_total >= static_cast<std::uint64_t>(i + 1); }, 10s);
    }
    seconds.assign(kConns, 0);  // 0: not dropped while watched
    std::vector<std::thread> watchers;
    for (int i = 0; i < kConns; ++i)
      watchers.emplace_back([&, i] {
        const auto left = std::chrono::duration_cast<milliseconds>(opened[static_cast<std::size_t>(i)] + kWatch - Clock::now());
        if (wait_end(fds[static_cast<std::size_t>(i)]->get(), std::max(left, 1ms)) == End::reset)
          seconds[static_cast<std::size_t>(i)] =
              static_cast<int>(std::lround(ms_between(opened[static_cast<std::size_t>(i)], Clock::now()) / 1000.0));
      });
    for (auto& t : watchers) t.join();
  };
  std::vector<int> a, b, c;
  std::thread ta([&] { run(9, a); });
  std::thread tb([&] { run(9, b); });
  std::thread tc([&] { run(10, c); });
  ta.join();
  tb.join();
  tc.join();
  auto show = [](const std::vector<int>& v) {
    std::string s;
    for (int x : v) s += std::to_string(x) + " ";
    return s;
  };
  EXPECT_EQ(a, b) << "seed 9 twice: " << show(a) << "/ " << show(b);
  EXPECT_NE(a, c) << "seeds 9 and 10 drew the same seconds: " << show(a);
  int dropped = 0;
  for (int x : a) dropped += x > 0;
  EXPECT_GT(dropped, 0) << "p = 0.5 a second dropped nothing in 6 s";
}

TEST(NetemProxy, ManySimultaneousConnectionsEchoAndClose) {
  TestServer server(TestServer::Mode::echo);
  auto o = options_to(server.port());
  set_link(o.up, 20, 10);
  set_link(o.down, 20, 10);
  netem::Proxy proxy(o);
  constexpr int kConns = 24;
  std::vector<std::thread> clients;
  std::atomic<int> good{0};
  for (int i = 0; i < kConns; ++i)
    clients.emplace_back([&, i] {
      const std::string payload = random_bytes(64 * 1024, 100 + static_cast<std::uint64_t>(i));
      Fd c(connect_loopback(proxy.port()));
      std::thread w([&] { send_all(c.get(), payload.data(), payload.size()); });
      const auto back = read_for(c.get(), payload.size(), 60s);
      if (back.bytes.size() != payload.size()) ::shutdown(c.get(), SHUT_RDWR);
      w.join();
      ::shutdown(c.get(), SHUT_WR);  // a FIN the proxy passes on; the echo server's comes back
      if (back.bytes == payload && wait_end(c.get(), 30s) == End::eof) ++good;
    });
  for (auto& t : clients) t.join();
  EXPECT_EQ(good.load(), kConns);
  eventually([&] { return proxy.stats().connections == 0; }, 10s);
  const auto s = proxy.stats();
  EXPECT_EQ(s.connections_total, static_cast<std::uint64_t>(kConns));
  EXPECT_EQ(s.connections, 0u) << "orderly closes did not close the proxy's connections";
  EXPECT_EQ(s.bytes_up, static_cast<std::uint64_t>(kConns) * 64 * 1024);
  EXPECT_EQ(s.drops, 0u);
}

TEST(NetemProxy, BackPressureBoundsHeldBytesDuringAStall) {
  TestServer sink(TestServer::Mode::sink);
  auto o = options_to(sink.port());
  o.max_held_bytes = 64 * 1024;
  netem::Proxy proxy(o);
  Fd c(connect_loopback(proxy.port()));
  proxy.stall_for(1500ms);
  const auto t0 = Clock::now();
  const std::string payload = random_bytes(4 * 1024 * 1024, 31);
  Writer w(c.get(), payload);
  // Filled to the limit and no further, and nothing delivered, while the stall lasts.
  const auto until = Clock::now() + 1200ms;
  bool full = false, bounded = true;
  while (Clock::now() < until && bounded) {
    const auto s = proxy.stats();
    bounded = s.held_bytes <= 64u * 1024 && s.max_held_bytes <= 64u * 1024;
    EXPECT_TRUE(bounded) << "held " << s.held_bytes << " bytes, at most " << s.max_held_bytes << ": over the 64 KiB limit";
    full = full || s.held_bytes == 64u * 1024;
    std::this_thread::sleep_for(2ms);  // sampling interval
  }
  EXPECT_TRUE(full) << "the proxy never held its limit: back-pressure was not reached";
  if (Clock::now() < t0 + 1500ms) {
    EXPECT_TRUE(sink.conns().empty() || sink.conns()[0].all.empty()) << "bytes were delivered during the stall";
  }
  ASSERT_TRUE(sink.wait([&](const auto& v) { return !v.empty() && v[0].all.size() == payload.size(); }, 60s));
  w.finish();
  EXPECT_TRUE(sink.conns()[0].all == payload);
  EXPECT_EQ(proxy.stats().max_held_bytes, 64u * 1024);
}

// Up 0 ms, down 200 ms: the echo server sees the bytes at once, the client 200 ms after that.
TEST(NetemProxy, DirectionsAreImpairedSeparately) {
  TestServer server(TestServer::Mode::echo);
  auto o = options_to(server.port());
  o.down.delay_ms = 200;
  netem::Proxy proxy(o);
  Fd c(connect_loopback(proxy.port()));
  for (int i = 0; i < 3; ++i) {
    const auto t0 = Clock::now();
    ASSERT_TRUE(send_all(c.get(), "abcd", 4));
    ASSERT_EQ(read_for(c.get(), 4, 10s).bytes, "abcd");
    const auto t1 = Clock::now();
    const auto conn = server.conns()[0];
    ASSERT_EQ(conn.all.size(), 4u * static_cast<std::size_t>(i + 1));
    const auto at_server = conn.reads.back().at;
    EXPECT_LT(ms_between(t0, at_server), 190.0) << "the up direction was delayed too";  // loose: 0 ms asked, 200 would fail
    EXPECT_GE(ms_between(at_server, t1), 200.0) << "the down direction was not delayed 200 ms";
  }
}

// A target that refuses: the client's connection is reset and counted.
TEST(NetemProxy, RefusedTargetResetsTheClient) {
  const int closed = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);  // bound, never listening: connect is refused
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(closed, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  socklen_t len = sizeof a;
  ::getsockname(closed, reinterpret_cast<sockaddr*>(&a), &len);
  Fd keep(closed);
  netem::Proxy proxy(options_to(ntohs(a.sin_port)));
  Fd c(connect_loopback(proxy.port()));
  EXPECT_EQ(wait_end(c.get(), 10s), End::reset);
  EXPECT_TRUE(eventually([&] { return proxy.stats().connect_failures == 1 && proxy.stats().connections == 0; }, 5s));
  EXPECT_EQ(proxy.stats().drops, 0u);
}

// A WebSocket handshake and frames through the proxy at 100 ms each way: every round trip
// crosses the link twice.
TEST(NetemProxy, WebSocketEchoThroughProxyTakesTwoDelays) {
  namespace net = boost::asio;
  namespace beast = boost::beast;
  namespace ws = beast::websocket;
  using tcp = net::ip::tcp;
  net::io_context server_ioc;
  tcp::acceptor acceptor(server_ioc, tcp::endpoint(net::ip::make_address("127.0.0.1"), 0));
  std::thread server([&] {
    beast::error_code ec;
    tcp::socket s(server_ioc);
    acceptor.accept(s, ec);
    if (ec) return;
    ws::stream<tcp::socket> w(std::move(s));
    w.accept(ec);
    if (ec) return;
    for (;;) {
      beast::flat_buffer b;
      w.read(b, ec);
      if (ec) return;
      w.text(w.got_text());
      w.write(b.data(), ec);
      if (ec) return;
    }
  });
  auto o = options_to(acceptor.local_endpoint().port());
  set_link(o.up, 100, 0);
  set_link(o.down, 100, 0);
  netem::Proxy proxy(o);
  net::io_context client_ioc;
  ws::stream<tcp::socket> client(client_ioc);
  try {
    client.next_layer().connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), proxy.port()));
    const auto h0 = Clock::now();
    client.handshake("127.0.0.1:" + std::to_string(proxy.port()), "/ws");
    EXPECT_GE(ms_between(h0, Clock::now()), 200.0) << "the handshake's request and reply each cross the link";
    for (int i = 0; i < 4; ++i) {
      const std::string msg = R"({"type":"ping","n":)" + std::to_string(i) + "}";
      const auto t0 = Clock::now();
      client.write(net::buffer(msg));
      beast::flat_buffer b;
      client.read(b);
      const double rtt = ms_between(t0, Clock::now());
      EXPECT_EQ(beast::buffers_to_string(b.data()), msg);
      EXPECT_GE(rtt, 200.0) << "frame " << i;
      EXPECT_LT(rtt, 5000.0) << "frame " << i;
    }
    client.close(ws::close_code::normal);
  } catch (const std::exception& e) {
    ADD_FAILURE() << "WebSocket client: " << e.what();
    beast::error_code ignored;
    client.next_layer().close(ignored);
    Fd poke(connect_loopback(acceptor.local_endpoint().port()));  // a server still in accept() gets a socket that closes at once
  }
  server.join();
}

// ---------------------------------------------------------------------------------------------
// Options and commands

TEST(NetemOptions, ValidateNamesFieldExpectedAndGot) {
  netem::Options o = options_to(8080);
  EXPECT_EQ(netem::validate(o), "");
  auto bad = o;
  bad.up.delay_ms = -5;
  EXPECT_EQ(netem::validate(bad), "up.delay_ms: expected 0..600000 ms, got -5");
  bad = o;
  bad.down.stall_every_ms = 100;
  bad.down.stall_ms = 100;
  EXPECT_NE(netem::validate(bad).find("down.stall_ms: expected less than stall_every_ms (100 ms"), std::string::npos);
  bad = o;
  bad.drop.per_second = 1.5;
  EXPECT_NE(netem::validate(bad).find("drop.per_second: expected a probability 0..1, got 1.5"), std::string::npos);
  bad = o;
  bad.target_port = 0;
  EXPECT_EQ(netem::validate(bad), "target port: expected 1..65535, got 0");
  bad = o;
  bad.max_held_bytes = 0;
  EXPECT_NE(netem::validate(bad).find("max_held_bytes: expected 1.."), std::string::npos);
  EXPECT_THROW(netem::Proxy{bad}, std::invalid_argument);
}

TEST(NetemOptions, HostPortParsing) {
  std::string h;
  unsigned short p = 0;
  netem::parse_host_port("127.0.0.1:8080", "--target", h, p);
  EXPECT_EQ(h, "127.0.0.1");
  EXPECT_EQ(p, 8080);
  netem::parse_host_port("[::1]:0", "--listen", h, p);
  EXPECT_EQ(h, "::1");
  EXPECT_EQ(p, 0);
  for (const char* bad : {"8080", "host:", ":80", "::1:80", "h:port", "h:70000", "[::1:80"}) {
    try {
      netem::parse_host_port(bad, "--target", h, p);
      ADD_FAILURE() << bad << " was accepted";
    } catch (const std::invalid_argument& e) {
      const std::string m = e.what();
      EXPECT_EQ(m.rfind("--target: expected ", 0), 0u) << m;
    }
  }
}

TEST(NetemCommands, BadLinesSayWhatWasExpectedAndChangeNothing) {
  TestServer sink(TestServer::Mode::sink);
  netem::Proxy proxy(options_to(sink.port()));
  const auto before = nlohmann::json{{"up", proxy.options().up.delay_ms}, {"down", proxy.options().down.stall_ms}};
  struct Case {
    const char* line;
    const char* expect;
  };
  for (const Case& c : std::vector<Case>{
           {"set", "set: expected at least one KEY=VALUE"},
           {"set delay_ms", "set: expected KEY=VALUE with KEY one of delay_ms"},
           {"set delay_ms=abc", "set: delay_ms expects an integer 0..600000 ms, got 'abc'"},
           {"set delay_ms=-1", "set: delay_ms expects an integer 0..600000 ms, got '-1'"},
           {"set delay_ms=100 speed=3", "set: unknown key 'speed' (expected one of delay_ms"},
           {"set drop_per_s=2", "set: drop_per_s expects a probability 0..1, got '2'"},
           {"set stall_every_ms=100 stall_ms=200", "set: up.stall_ms: expected less than stall_every_ms (100 ms"},
           {"stall", "stall: expected 'stall MS', got 'stall'"},
           {"stall soon", "stall: expected a duration 0..600000 ms, got 'soon'"},
           {"drop now", "drop: expected 'drop', got 'drop now'"},
           {"stats all", "stats: expected 'stats', got 'stats all'"},
           {"delay 100", "unknown command 'delay' (expected set KEY=VALUE..., stall MS, drop, stats or quit)"},
       }) {
    const auto r = netem::run_line(proxy, c.line);
    EXPECT_EQ(r.error.rfind(c.expect, 0), 0u) << "line '" << c.line << "' gave: " << r.error;
    EXPECT_TRUE(r.out.empty());
    EXPECT_FALSE(r.quit);
  }
  // "set delay_ms=100 speed=3" failed on its second key: the first must not have been applied.
  EXPECT_EQ((nlohmann::json{{"up", proxy.options().up.delay_ms}, {"down", proxy.options().down.stall_ms}}), before);
  EXPECT_TRUE(netem::run_line(proxy, "").error.empty());
  EXPECT_TRUE(netem::run_line(proxy, "# a comment").error.empty());
}

TEST(NetemCommands, SetChangesTheLinkAndStatsIsJson) {
  TestServer server(TestServer::Mode::echo);
  netem::Proxy proxy(options_to(server.port()));
  auto r = netem::run_line(proxy, "set delay_ms=250 jitter_ms=50 down_rate_bytes_s=1000000 drop_after_ms=600000");
  ASSERT_EQ(r.error, "");
  const auto o = proxy.options();
  EXPECT_EQ(o.up.delay_ms, 250);
  EXPECT_EQ(o.down.delay_ms, 250);
  EXPECT_EQ(o.up.jitter_ms, 50);
  EXPECT_EQ(o.up.rate_bytes_s, 0);
  EXPECT_EQ(o.down.rate_bytes_s, 1000000);
  EXPECT_EQ(o.drop.after_ms, 600000);
  Fd c(connect_loopback(proxy.port()));
  const auto t0 = Clock::now();
  ASSERT_TRUE(send_all(c.get(), "ping", 4));
  EXPECT_EQ(read_for(c.get(), 4, 10s).bytes, "ping");
  EXPECT_GE(ms_between(t0, Clock::now()), 500.0) << "set delay_ms=250 was not applied to both directions";
  eventually([&] { return proxy.stats().bytes_down == 4; }, 5s);  // counted when the write completes
  r = netem::run_line(proxy, "stats");
  ASSERT_EQ(r.error, "");
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j.at("connections"), 1);
  EXPECT_EQ(j.at("bytes_up"), 4);
  EXPECT_EQ(j.at("bytes_down"), 4);
  for (const char* k : {"connections_total", "chunks_up", "chunks_down", "max_held_bytes", "held_bytes", "drops", "connect_failures"})
    EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_TRUE(netem::run_line(proxy, "quit").quit);
}

// ---------------------------------------------------------------------------------------------
// telearm-netem as a child process

// `cmd` through sh with stdin from `input`; stdout, stderr and the exit code.
struct Run {
  int code = -1;
  std::string out, err;
};

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Run run_netem(const std::string& args, const std::string& input = "") {
  static int counter = 0;
  const auto dir = std::filesystem::temp_directory_path() / ("telearm_netem_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "in") << input;
  const std::string cmd = std::string("timeout 60 ") + TELEARM_NETEM_EXE + " " + args + " <" + (dir / "in").string() + " >" +
                          (dir / "out").string() + " 2>" + (dir / "err").string();
  const int status = std::system(cmd.c_str());
  Run r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = slurp(dir / "out");
  r.err = slurp(dir / "err");
  std::filesystem::remove_all(dir);
  return r;
}

TEST(NetemCli, BadOptionsSayWhatWasExpected) {
  struct Case {
    const char* args;
    const char* expect;
  };
  for (const Case& c : std::vector<Case>{
           {"", "--target is required"},
           {"--target 127.0.0.1:8080 --delay-ms -5", "--delay-ms"},
           {"--target 127.0.0.1:8080 --up-jitter-ms 700000", "--up-jitter-ms"},
           {"--target 127.0.0.1:8080 --drop-per-s 2", "--drop-per-s"},
           {"--target 127.0.0.1:8080 --speed 3", "--speed"},
           {"--target 8080", "--target: expected HOST:PORT (e.g. 127.0.0.1:8080, [::1]:8080), got '8080'"},
           {"--target 127.0.0.1:8080 --listen 127.0.0.1:99999", "--listen: expected a port 0..65535 after the last ':', got '99999'"},
           {"--target 127.0.0.1:8080 --listen nowhere:0", "listen host: expected an IP address or localhost, got 'nowhere'"},
           {"--target 127.0.0.1:8080 --stall-every-ms 100 --stall-ms 300",
            "up.stall_ms: expected less than stall_every_ms (100 ms; a stall that long never ends), got 300"},
       }) {
    const auto r = run_netem(c.args);
    EXPECT_NE(r.code, 0) << c.args;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.args << "\nstderr: " << r.err;
    EXPECT_EQ(r.out, "") << c.args;
  }
}

TEST(NetemCli, ListeningLineThenStatsAndMessagesForBadLines) {
  // The command line of docs/netem.md (nothing connects, so the target need not listen).
  const auto r = run_netem("--listen 127.0.0.1:0 --target 127.0.0.1:9 --delay-ms 100 --jitter-ms 50 --stall-every-ms 2000 "
                           "--stall-ms 300 --rate-bytes-s 0 --seed 1 --down-delay-ms 7 --exit-on-stdin-eof",
                           "stats\nset bogus=1\nstall x\nset delay_ms=250 jitter_ms=50\nstall 500\ndrop\n\n# note\nstats\n");
  EXPECT_EQ(r.code, 0) << r.err;
  std::istringstream out(r.out);
  std::string first, s1, s2, extra;
  std::getline(out, first);
  std::getline(out, s1);
  std::getline(out, s2);
  EXPECT_FALSE(std::getline(out, extra)) << "unexpected stdout: " << extra;
  EXPECT_EQ(first.rfind("listening 127.0.0.1:", 0), 0u) << first;
  EXPECT_GT(std::stoi(first.substr(std::strlen("listening 127.0.0.1:"))), 0);
  EXPECT_EQ(nlohmann::json::parse(s1).at("connections_total"), 0);
  EXPECT_TRUE(nlohmann::json::parse(s2).contains("max_held_bytes"));
  EXPECT_NE(r.err.find("set: unknown key 'bogus'"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("stall: expected a duration 0..600000 ms, got 'x'"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 2) << "one message a bad line, nothing else: " << r.err;
}

// The program forwarding for real: first line, a delayed echo, stats, quit.
TEST(NetemCli, ForwardsWithDelayAndQuits) {
  TestServer server(TestServer::Mode::echo);
  int in[2], out[2];
  ASSERT_EQ(::pipe2(in, O_CLOEXEC), 0);
  ASSERT_EQ(::pipe2(out, O_CLOEXEC), 0);
  const std::string target = "127.0.0.1:" + std::to_string(server.port());
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::dup2(in[0], STDIN_FILENO);
    ::dup2(out[1], STDOUT_FILENO);
    // --exit-on-stdin-eof: if the test fails before `quit`, closing the pipe still ends the child.
    ::execl(TELEARM_NETEM_EXE, TELEARM_NETEM_EXE, "--target", target.c_str(), "--up-delay-ms", "120", "--seed", "4",
            "--exit-on-stdin-eof", static_cast<char*>(nullptr));
    _exit(127);
  }
  ::close(in[0]);
  ::close(out[1]);
  Fd to_child(in[1]), from_child(out[0]);
  auto line = [&](milliseconds deadline) {
    std::string s;
    const auto end = Clock::now() + deadline;
    while (Clock::now() < end) {
      pollfd p{from_child.get(), POLLIN, 0};
      if (::poll(&p, 1, 50) <= 0) continue;
      char ch;
      if (::read(from_child.get(), &ch, 1) != 1) break;
      if (ch == '\n') return s;
      s += ch;
    }
    return std::string("(no line: ") + s + ")";
  };
  const auto first = line(20s);
  ASSERT_EQ(first.rfind("listening 127.0.0.1:", 0), 0u) << first;
  const auto port = static_cast<unsigned short>(std::stoi(first.substr(std::strlen("listening 127.0.0.1:"))));
  {
    Fd c(connect_loopback(port));
    const auto t0 = Clock::now();
    ASSERT_TRUE(send_all(c.get(), "hello", 5));
    EXPECT_EQ(read_for(c.get(), 5, 10s).bytes, "hello");
    EXPECT_GE(ms_between(t0, Clock::now()), 120.0);
  }
  const std::string cmds = "stats\nquit\n";
  ASSERT_TRUE(::write(to_child.get(), cmds.data(), cmds.size()) == static_cast<ssize_t>(cmds.size()));
  const auto stats = nlohmann::json::parse(line(10s));
  EXPECT_EQ(stats.at("connections_total"), 1);
  EXPECT_EQ(stats.at("bytes_up"), 5);
  int status = 0;
  const auto until = Clock::now() + 10s;
  pid_t done = 0;
  while ((done = ::waitpid(pid, &status, WNOHANG)) == 0 && Clock::now() < until) {
    pollfd none{-1, 0, 0};
    ::poll(&none, 0, 20);  // the child was told to quit; it gets 10 s, checked every 20 ms
  }
  if (done == 0) {
    ::kill(pid, SIGKILL);
    ::waitpid(pid, &status, 0);
    ADD_FAILURE() << "telearm-netem did not exit after quit";
  } else {
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  }
}

}  // namespace
