// WebServer over real loopback sockets with a Beast client and a fake StationApi: access rules
// (token, cookie, Origin, Host), static files, the control lease, forwarding, bad input, the state
// push and its latest-value behaviour with slow clients, connection limits and timeouts, and
// shutdown.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <fstream>

#include "fake_station_api.hpp"
#include "telearm/server/web_server.hpp"
#include "ws_test_client.hpp"

namespace {

using namespace std::chrono_literals;
using telearm::server::ServerOptions;
using telearm::server::WebServer;
using telearm::testing::FakeStationApi;
using telearm::testing::http_get;
using telearm::testing::json;
using telearm::testing::WsClient;
namespace fs = std::filesystem;

const std::string kToken = "0123456789abcdef0123456789abcdef";

struct Rig {
  explicit Rig(ServerOptions o = {}, FakeStationApi::Options so = {}) : station(so) {
    o.port = 0;
    if (o.token.empty()) o.token = kToken;
    server = std::make_unique<WebServer>(o, station);
    port = server->start();
  }
  std::string ws_target(const std::string& token = kToken) const { return "/ws?token=" + token; }
  std::unique_ptr<WsClient> client() {
    auto c = std::make_unique<WsClient>();
    EXPECT_EQ(c->connect(port, ws_target()), 101U);
    EXPECT_TRUE(c->wait_type("welcome").has_value());
    return c;
  }
  FakeStationApi station;
  std::unique_ptr<WebServer> server;
  unsigned short port = 0;
};

template <class Pred>
bool eventually(Pred p, std::chrono::milliseconds timeout = 2000ms) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    if (p()) return true;
    std::this_thread::sleep_for(5ms);
  }
  return p();
}

// A temporary UI tree: root/{index.html, app.js, ...}, root/sub/index.html, and a secret beside root.
struct UiDir {
  UiDir() {
    base = fs::temp_directory_path() / ("telearm_server_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    root = base / "ui";
    fs::create_directories(root / "sub");
    write(root / "index.html", "<html>index</html>");
    write(root / "sub" / "index.html", "<html>sub</html>");
    for (const char* f : {"app.js", "style.css", "icon.svg", "img.png", "data.json", "mod.wasm", "app.js.map", "arm.stl", "arm.dae", "blob.bin"})
      write(root / f, std::string("content of ") + f);
    write(base / "secret.txt", "SECRET");
    write(root / ".hidden", "HIDDEN");
    fs::create_symlink(base / "secret.txt", root / "link_out.txt");
    fs::create_directories(base / "meshes");
    write(base / "meshes" / "link1.stl", "solid link1");
  }
  ~UiDir() {
    std::error_code ec;
    fs::remove_all(base, ec);
  }
  static void write(const fs::path& p, const std::string& s) { std::ofstream(p, std::ios::binary) << s; }
  static inline int counter = 0;
  fs::path base, root;
};

// A raw TCP connection (POSIX) for what Beast's client will not send (duplicate headers, no Host,
// oversized requests) and for reads with deadlines. `to` and `from` are IP literals.
class Raw {
 public:
  explicit Raw(unsigned short port, const std::string& to = "127.0.0.1", const std::string& from = {}) {
    const bool v6 = to.find(':') != std::string::npos;
    fd_ = ::socket(v6 ? AF_INET6 : AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd_ < 0) return;
    if (!from.empty()) {
      sockaddr_in a{};
      a.sin_family = AF_INET;
      ::inet_pton(AF_INET, from.c_str(), &a.sin_addr);
      if (::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
        close();
        return;
      }
    }
    if (!connect_to(port, to)) close();
  }
  /// An unconnected IPv4 socket (connect_to later).
  Raw() : fd_(::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0)) {}
  ~Raw() { close(); }
  Raw(const Raw&) = delete;
  Raw& operator=(const Raw&) = delete;

  bool connect_to(unsigned short port, const std::string& to = "127.0.0.1") {
    if (to.find(':') != std::string::npos) {
      sockaddr_in6 a{};
      a.sin6_family = AF_INET6;
      a.sin6_port = htons(port);
      ::inet_pton(AF_INET6, to.c_str(), &a.sin6_addr);
      return ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    }
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    ::inet_pton(AF_INET, to.c_str(), &a.sin_addr);
    return ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  }
  bool ok() const { return fd_ >= 0; }
  void close() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

  bool send(const std::string& s) {
    std::size_t done = 0;
    while (done < s.size()) {
      const ssize_t n = ::send(fd_, s.data() + done, s.size() - done, MSG_NOSIGNAL);
      if (n <= 0) return false;
      done += static_cast<std::size_t>(n);
    }
    return true;
  }

  /// Reads until the peer closes (FIN or reset) or the timeout; `closed()` says which.
  std::string read_until_close(std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (!closed_ && read_some(end)) {
    }
    return std::exchange(in_, {});
  }
  /// true when the peer closed within the timeout (anything it sent is discarded).
  bool wait_closed(std::chrono::milliseconds timeout) {
    read_until_close(timeout);
    return closed_;
  }
  /// One response: the head, then Content-Length bytes of body (none without the header, e.g. 101).
  /// Empty when the connection closed or the timeout passed first.
  std::string read_response(std::chrono::milliseconds timeout = 3000ms) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      if (const auto head_end = in_.find("\r\n\r\n"); head_end != std::string::npos) {
        std::size_t length = 0;
        std::string head = in_.substr(0, head_end);
        std::transform(head.begin(), head.end(), head.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
        if (const auto cl = head.find("\r\ncontent-length:"); cl != std::string::npos) length = std::stoul(head.substr(cl + 17));
        if (in_.size() >= head_end + 4 + length) {
          std::string r = in_.substr(0, head_end + 4 + length);
          in_.erase(0, r.size());
          return r;
        }
      }
      if (closed_ || !read_some(end)) return {};
    }
  }
  bool closed() const { return closed_; }

 private:
  // Waits for input until `end`; false on timeout.
  bool read_some(std::chrono::steady_clock::time_point end) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now()).count();
    if (left <= 0) return false;
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left)) <= 0) return false;
    char buf[65536];
    const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
    if (n <= 0) {
      closed_ = true;  // EOF or reset
      return true;
    }
    in_.append(buf, static_cast<std::size_t>(n));
    return true;
  }
  int fd_ = -1;
  std::string in_;
  bool closed_ = false;
};

unsigned status_of(const std::string& response) {
  if (response.rfind("HTTP/1.", 0) != 0 || response.size() < 12) return 0;
  return static_cast<unsigned>(std::stoul(response.substr(9, 3)));
}

std::string body_of(const std::string& response) {
  const auto p = response.find("\r\n\r\n");
  return p == std::string::npos ? std::string{} : response.substr(p + 4);
}

// One raw request on a fresh connection; the response (empty on close/timeout).
std::string raw_request(unsigned short port, const std::string& request, const std::string& to = "127.0.0.1") {
  Raw r(port, to);
  if (!r.ok() || !r.send(request)) return {};
  return r.read_response();
}

const std::string kUpgradeHeaders =
    "Connection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n";

// --- access -------------------------------------------------------------------------------------

TEST(WebServerAccess, HttpNeedsTheToken) {
  Rig rig;
  auto r = http_get(rig.port, "/");
  EXPECT_EQ(r.status, 401U);
  EXPECT_NE(r.content_type.find("text/plain"), std::string::npos);
  EXPECT_NE(r.body.find("missing token"), std::string::npos);
  r = http_get(rig.port, "/?token=wrong");
  EXPECT_EQ(r.status, 401U);
  EXPECT_NE(r.body.find("wrong token"), std::string::npos);
  r = http_get(rig.port, "/?token=" + kToken.substr(0, 31));  // a prefix is not the token
  EXPECT_EQ(r.status, 401U);
  r = http_get(rig.port, "/api/welcome", {{"Cookie", "telearm_token=nope"}});
  EXPECT_EQ(r.status, 401U);
  r = http_get(rig.port, "/?token=" + kToken);
  EXPECT_EQ(r.status, 200U);
}

TEST(WebServerAccess, WebSocketNeedsTheToken) {
  Rig rig;
  WsClient a, b, c;
  EXPECT_EQ(a.connect(rig.port, "/ws"), 401U);
  EXPECT_EQ(b.connect(rig.port, "/ws?token=wrong"), 401U);
  EXPECT_EQ(c.connect(rig.port, rig.ws_target()), 101U);
  EXPECT_TRUE(eventually([&] { return rig.server->counters().clients_total == 1U; }));  // counted after the 101 is written
}

TEST(WebServerAccess, ForeignOriginIsRefused) {
  Rig rig;
  const std::string p = std::to_string(rig.port);
  WsClient evil, evil_port, same_ip, same_name, none;
  EXPECT_EQ(evil.connect(rig.port, rig.ws_target(), {{"Origin", "http://evil.example"}}), 403U);
  EXPECT_EQ(evil_port.connect(rig.port, rig.ws_target(), {{"Origin", "http://127.0.0.1:1"}}), 403U);
  EXPECT_EQ(same_ip.connect(rig.port, rig.ws_target(), {{"Origin", "http://127.0.0.1:" + p}}), 101U);
  EXPECT_EQ(same_name.connect(rig.port, rig.ws_target(), {{"Origin", "http://localhost:" + p}}), 101U);
  EXPECT_EQ(none.connect(rig.port, rig.ws_target()), 101U);  // CLI clients send no Origin
}

TEST(WebServerAccess, CookieWorksAfterTheFirstLoad) {
  UiDir ui;
  ServerOptions o;
  o.static_dir = ui.root.string();
  Rig rig(o);
  auto first = http_get(rig.port, "/?token=" + kToken);
  ASSERT_EQ(first.status, 200U);
  EXPECT_NE(first.set_cookie.find("telearm_token=" + kToken), std::string::npos);
  EXPECT_NE(first.set_cookie.find("HttpOnly"), std::string::npos);
  EXPECT_NE(first.set_cookie.find("SameSite=Strict"), std::string::npos);
  const std::string cookie = "other=1; telearm_token=" + kToken;
  auto js = http_get(rig.port, "/app.js", {{"Cookie", cookie}});
  EXPECT_EQ(js.status, 200U);
  EXPECT_TRUE(js.set_cookie.empty());
  WsClient ws;
  EXPECT_EQ(ws.connect(rig.port, "/ws", {{"Cookie", cookie}, {"Origin", "http://127.0.0.1:" + std::to_string(rig.port)}}), 101U);
  WsClient bad;
  EXPECT_EQ(bad.connect(rig.port, "/ws", {{"Cookie", "telearm_token=" + kToken + "x"}}), 401U);
}

TEST(WebServerAccess, RandomTokenIsInTheUrl) {
  FakeStationApi st;
  ServerOptions o;
  o.port = 0;
  WebServer s(o, st);
  const auto port = s.start();
  EXPECT_EQ(s.token().size(), 32U);
  EXPECT_EQ(s.url(), "http://127.0.0.1:" + std::to_string(port) + "/?token=" + s.token());
  EXPECT_EQ(http_get(port, "/?token=" + s.token()).status, 200U);
  FakeStationApi st2;
  WebServer s2(o, st2);
  EXPECT_NE(s2.token(), s.token());
}

// A GET of `target` with the given header lines ("Name: value\r\n" each).
std::string raw_get(const std::string& target, const std::string& header_lines, const std::string& version = "1.1") {
  return "GET " + target + " HTTP/" + version + "\r\n" + header_lines + "\r\n";
}

TEST(WebServerAccess, HostHeaderIsChecked) {
  Rig rig;
  const std::string p = std::to_string(rig.port), t = "/api/welcome?token=" + kToken;
  for (const std::string& host : std::vector<std::string>{"localhost:" + p, "LocalHost:" + p, "127.0.0.1:" + p}) {
    EXPECT_EQ(status_of(raw_request(rig.port, raw_get(t, "Host: " + host + "\r\n"))), 200U) << host;
  }
  // DNS rebinding: a page of evil.example whose name now resolves to 127.0.0.1 sends its own name.
  for (const std::string& host : std::vector<std::string>{"evil.example:" + p, "evil.example", "localhost.:" + p, "127.0.0.1:1", "127.0.0.1",
                                 "127.1:" + p, "192.168.1.5:" + p, "[::1]:" + p, "localhost:" + p + "x", ":" + p, ""}) {
    const auto r = raw_request(rig.port, raw_get(t, "Host: " + host + "\r\n"));
    EXPECT_EQ(status_of(r), 421U) << "'" << host << "'";
    EXPECT_NE(body_of(r).find("wrong Host '" + host + "'"), std::string::npos) << body_of(r);
    EXPECT_NE(body_of(r).find("localhost:" + p), std::string::npos) << body_of(r);
  }
  // Refused before the token is looked at, and for the WebSocket upgrade too.
  EXPECT_EQ(status_of(raw_request(rig.port, raw_get("/", "Host: evil.example:" + p + "\r\n"))), 421U);
  EXPECT_EQ(status_of(raw_request(rig.port, raw_get("/ws?token=" + kToken, "Host: evil.example:" + p + "\r\n" + kUpgradeHeaders))), 421U);
  EXPECT_EQ(status_of(raw_request(rig.port, raw_get("/ws?token=" + kToken, "Host: localhost:" + p + "\r\n" + kUpgradeHeaders))), 101U);
  // HTTP/1.1 needs a Host; HTTP/1.0 does not.
  const auto missing = raw_request(rig.port, raw_get(t, ""));
  EXPECT_EQ(status_of(missing), 400U);
  EXPECT_NE(body_of(missing).find("missing Host"), std::string::npos) << body_of(missing);
  EXPECT_EQ(status_of(raw_request(rig.port, raw_get(t, "", "1.0"))), 200U);
  // Two Host headers: which one counts is not defined.
  const auto two = raw_request(rig.port, raw_get(t, "Host: 127.0.0.1:" + p + "\r\nHost: evil.example\r\n"));
  EXPECT_EQ(status_of(two), 403U);
  EXPECT_NE(body_of(two).find("more than one Host"), std::string::npos) << body_of(two);
}

TEST(WebServerAccess, OnAllInterfacesAnyAddressIsAHostButNoOtherName) {
  ServerOptions o;
  o.listen = "0.0.0.0";
  Rig rig(o);
  const std::string p = std::to_string(rig.port), t = "/api/welcome?token=" + kToken;
  for (const std::string& host : std::vector<std::string>{"192.168.77.1:" + p, "10.0.0.1:" + p, "localhost:" + p, "127.0.0.1:" + p, "[fd00::2]:" + p})
    EXPECT_EQ(status_of(raw_request(rig.port, raw_get(t, "Host: " + host + "\r\n"))), 200U) << host;
  for (const std::string& host : std::vector<std::string>{"evil.example:" + p, "192.168.77.1.nip.io:" + p, "192.168.77.1:1"}) {
    const auto r = raw_request(rig.port, raw_get(t, "Host: " + host + "\r\n"));
    EXPECT_EQ(status_of(r), 421U) << host;
    EXPECT_NE(body_of(r).find("any IP address:" + p), std::string::npos) << body_of(r);
  }
}

TEST(WebServerAccess, Ipv6ListenerAcceptsBracketedLoopback) {
  FakeStationApi st;
  ServerOptions o;
  o.listen = "::1";
  o.port = 0;
  o.token = kToken;
  WebServer s(o, st);
  unsigned short port = 0;
  try {
    port = s.start();
  } catch (const std::runtime_error& e) {
    GTEST_SKIP() << "no IPv6 loopback here: " << e.what();
  }
  const std::string p = std::to_string(port), t = "/api/welcome?token=" + kToken;
  for (const std::string& host : std::vector<std::string>{"[::1]:" + p, "[0:0:0:0:0:0:0:1]:" + p, "localhost:" + p, "127.0.0.1:" + p})
    EXPECT_EQ(status_of(raw_request(port, raw_get(t, "Host: " + host + "\r\n"), "::1")), 200U) << host;
  for (const std::string& host : std::vector<std::string>{"[fd00::2]:" + p, "evil.example:" + p, "::1:" + p, "[::1:" + p})
    EXPECT_EQ(status_of(raw_request(port, raw_get(t, "Host: " + host + "\r\n"), "::1")), 421U) << host;
}

TEST(WebServerAccess, DuplicateOriginIsRefused) {
  Rig rig;
  const std::string p = std::to_string(rig.port), host = "Host: 127.0.0.1:" + p + "\r\n";
  const std::string good = "Origin: http://127.0.0.1:" + p + "\r\n", evil = "Origin: http://evil.example\r\n";
  const std::string ws = "/ws?token=" + kToken;
  EXPECT_EQ(status_of(raw_request(rig.port, raw_get(ws, host + kUpgradeHeaders + good))), 101U);
  EXPECT_EQ(status_of(raw_request(rig.port, raw_get(ws, host + kUpgradeHeaders + evil))), 403U);
  // Before, only the first was checked: an allowed one ahead of a foreign one passed.
  for (const std::string& origins : std::vector<std::string>{good + evil, evil + good, good + good}) {
    const auto r = raw_request(rig.port, raw_get(ws, host + kUpgradeHeaders + origins));
    EXPECT_EQ(status_of(r), 403U) << origins;
    EXPECT_NE(body_of(r).find("more than one Origin"), std::string::npos) << body_of(r);
  }
  EXPECT_EQ(status_of(raw_request(rig.port, raw_get("/api/welcome?token=" + kToken, host + good + evil))), 403U);
}

// --- HTTP ---------------------------------------------------------------------------------------

TEST(WebServerHttp, StaticFilesHaveTheirContentTypes) {
  UiDir ui;
  ServerOptions o;
  o.static_dir = ui.root.string();
  Rig rig(o);
  const std::string q = "?token=" + kToken;
  auto index = http_get(rig.port, "/" + q);
  EXPECT_EQ(index.body, "<html>index</html>");
  EXPECT_EQ(index.content_type, "text/html; charset=utf-8");
  EXPECT_EQ(http_get(rig.port, "/index.html" + q).body, "<html>index</html>");
  EXPECT_EQ(http_get(rig.port, "/sub/" + q).body, "<html>sub</html>");
  EXPECT_EQ(http_get(rig.port, "/sub" + q).body, "<html>sub</html>");
  const std::vector<std::pair<std::string, std::string>> types = {
      {"app.js", "text/javascript; charset=utf-8"}, {"style.css", "text/css; charset=utf-8"}, {"icon.svg", "image/svg+xml"},
      {"img.png", "image/png"}, {"data.json", "application/json"}, {"mod.wasm", "application/wasm"},
      {"app.js.map", "application/json"}, {"arm.stl", "model/stl"}, {"arm.dae", "model/vnd.collada+xml"},
      {"blob.bin", "application/octet-stream"}};
  for (const auto& [file, type] : types) {
    auto r = http_get(rig.port, "/" + file + q);
    EXPECT_EQ(r.status, 200U) << file;
    EXPECT_EQ(r.content_type, type) << file;
    EXPECT_EQ(r.body, "content of " + file) << file;
  }
  EXPECT_EQ(http_get(rig.port, "/missing.js" + q).status, 404U);
}

TEST(WebServerHttp, TraversalIsRefused) {
  UiDir ui;
  ServerOptions o;
  o.static_dir = ui.root.string();
  Rig rig(o);
  const std::string q = "?token=" + kToken;
  for (const auto& t : std::vector<std::string>{"/../secret.txt", "/%2e%2e/secret.txt", "/%2E%2E%2Fsecret.txt", "/sub/../../secret.txt",
                              "/sub/%2e%2e/%2e%2e/secret.txt", "/..%5csecret.txt", "//etc/passwd", "/" + (ui.base / "secret.txt").string(),
                              "/link_out.txt", "/.hidden", "/%00index.html", "/%zz"}) {
    auto r = http_get(rig.port, t + q);
    EXPECT_TRUE(r.status == 404U || r.status == 400U) << t << " -> " << r.status;
    EXPECT_EQ(r.body.find("SECRET"), std::string::npos) << t;
  }
}

TEST(WebServerHttp, ExtraStaticRootAndWelcome) {
  UiDir ui;
  ServerOptions o;
  o.static_dir = ui.root.string();
  Rig rig(o);
  rig.server->add_static_root("/meshes", (ui.base / "meshes").string());
  const std::string q = "?token=" + kToken;
  auto mesh = http_get(rig.port, "/meshes/link1.stl" + q);
  EXPECT_EQ(mesh.status, 200U);
  EXPECT_EQ(mesh.body, "solid link1");
  EXPECT_EQ(mesh.content_type, "model/stl");
  EXPECT_EQ(http_get(rig.port, "/meshes/../ui/index.html" + q).status, 404U);
  auto w = http_get(rig.port, "/api/welcome" + q);
  EXPECT_EQ(w.status, 200U);
  EXPECT_EQ(w.content_type, "application/json");
  const json j = json::parse(w.body);
  EXPECT_EQ(j["type"], "welcome");
  EXPECT_EQ(j["model"]["name"], "fake6");
  EXPECT_TRUE(j["server"].contains("clients"));
}

// The URDF's folder (served at /meshes/) also holds the .urdf and maybe scripts: only mesh and
// texture types come out of an extra root; the UI root serves whatever it holds.
TEST(WebServerHttp, ExtraRootsServeOnlyMeshAndTextureTypes) {
  UiDir ui;
  const fs::path m = ui.base / "meshes";
  fs::create_directories(m / "visual");
  UiDir::write(m / "robot.urdf", "<robot name=\"r\"/>");
  UiDir::write(m / "PART.STL", "solid part");
  UiDir::write(m / "tex.PNG", "png");
  UiDir::write(m / "arm.glb", "glb");
  UiDir::write(m / "visual" / "link.dae", "<COLLADA/>");
  UiDir::write(m / "run.sh", "#!/bin/sh");
  UiDir::write(m / "noext", "x");
  UiDir::write(m / "index.html", "<html>meshes</html>");
  fs::create_symlink(m / "robot.urdf", m / "alias.stl");
  ServerOptions o;
  o.static_dir = ui.root.string();
  Rig rig(o);
  rig.server->add_static_root("/meshes/", m.string());
  const std::string q = "?token=" + kToken;
  const std::vector<std::pair<std::string, std::string>> served = {
      {"link1.stl", "model/stl"}, {"PART.STL", "model/stl"}, {"tex.PNG", "image/png"}, {"arm.glb", "model/gltf-binary"},
      {"visual/link.dae", "model/vnd.collada+xml"}};
  for (const auto& [file, type] : served) {
    const auto r = http_get(rig.port, "/meshes/" + file + q);
    EXPECT_EQ(r.status, 200U) << file;
    EXPECT_EQ(r.content_type, type) << file;
  }
  for (const std::string& file : std::vector<std::string>{"robot.urdf", "run.sh", "noext", "alias.stl", "", "visual/", "index.html"}) {
    const auto r = http_get(rig.port, "/meshes/" + file + q);
    EXPECT_EQ(r.status, 404U) << file;
    EXPECT_EQ(r.body.find("<robot"), std::string::npos) << file;
    EXPECT_EQ(r.body.find("#!/bin/sh"), std::string::npos) << file;
  }
  const auto urdf = http_get(rig.port, "/meshes/robot.urdf" + q);
  EXPECT_NE(urdf.body.find("only mesh and texture files"), std::string::npos) << urdf.body;
  EXPECT_NE(urdf.body.find(".stl"), std::string::npos) << urdf.body;
  EXPECT_NE(urdf.body.find("'robot.urdf'"), std::string::npos) << urdf.body;
  // The UI root keeps serving every type it has.
  EXPECT_EQ(http_get(rig.port, "/data.json" + q).status, 200U);
  EXPECT_EQ(http_get(rig.port, "/app.js" + q).status, 200U);
  EXPECT_EQ(http_get(rig.port, "/" + q).body, "<html>index</html>");
}

TEST(WebServerHttp, WithoutTheUiAPlainPageSaysSo) {
  Rig rig;
  auto r = http_get(rig.port, "/?token=" + kToken);
  EXPECT_EQ(r.status, 200U);
  EXPECT_NE(r.body.find("not built"), std::string::npos);
  EXPECT_EQ(http_get(rig.port, "/app.js?token=" + kToken).status, 404U);
}

// --- WebSocket messages -------------------------------------------------------------------------

TEST(WebServerWs, WelcomeOnConnectAndHello) {
  Rig rig;
  WsClient c;
  ASSERT_EQ(c.connect(rig.port, rig.ws_target()), 101U);
  auto w = c.wait_type("welcome");
  ASSERT_TRUE(w);
  EXPECT_EQ((*w)["api"], 1);
  EXPECT_TRUE((*w)["client"].is_number_unsigned());
  EXPECT_EQ((*w)["model"]["dof"], 6);
  c.send({{"type", "hello"}, {"api", 1}, {"id", "h1"}});
  auto w2 = c.wait_type("welcome");
  ASSERT_TRUE(w2);
  EXPECT_EQ((*w2)["id"], "h1");
  EXPECT_EQ((*w2)["client"], (*w)["client"]);
}

TEST(WebServerWs, LeaseTakeRefuseReleaseTransfer) {
  Rig rig;
  auto a = rig.client();
  auto b = rig.client();
  a->send({{"type", "lease"}, {"action", "take"}, {"id", 1}});
  auto r = a->wait_reply(1);
  ASSERT_TRUE(r);
  EXPECT_TRUE((*r)["ok"].get<bool>());
  auto push = b->wait_type("lease");
  ASSERT_TRUE(push);
  EXPECT_EQ((*push)["holder"], (*r)["holder"]);

  b->send({{"type", "lease"}, {"action", "take"}, {"id", 2}});
  r = b->wait_reply(2);
  ASSERT_TRUE(r);
  EXPECT_FALSE((*r)["ok"].get<bool>());
  EXPECT_EQ((*r)["code"], "no_lease");
  b->send({{"type", "lease"}, {"action", "release"}, {"id", 3}});
  r = b->wait_reply(3);
  ASSERT_TRUE(r);
  EXPECT_EQ((*r)["code"], "no_lease");  // not its lease to release

  a->send({{"type", "lease"}, {"action", "release"}, {"id", 4}});
  r = a->wait_reply(4);
  ASSERT_TRUE(r);
  EXPECT_TRUE((*r)["ok"].get<bool>());
  push = b->wait_for([](const json& j) { return j.value("type", "") == "lease" && j["holder"].is_null(); });
  EXPECT_TRUE(push);
  EXPECT_TRUE(eventually([&] { return rig.station.lease_lost_count() == 1; }));  // nobody in control: hold

  b->send({{"type", "lease"}, {"action", "take"}, {"id", 5}});
  r = b->wait_reply(5);
  ASSERT_TRUE(r);
  EXPECT_TRUE((*r)["ok"].get<bool>());
  a->send({{"type", "lease"}, {"action", "juggle"}, {"id", 6}});
  r = a->wait_reply(6);
  ASSERT_TRUE(r);
  EXPECT_EQ((*r)["code"], "bad_message");
}

TEST(WebServerWs, HolderDisconnectLosesTheLease) {
  Rig rig;
  auto a = rig.client();
  auto b = rig.client();
  a->send({{"type", "lease"}, {"action", "take"}, {"id", 1}});
  ASSERT_TRUE(a->wait_reply(1));
  ASSERT_TRUE(b->wait_type("lease"));
  a.reset();  // socket closed without a close frame
  EXPECT_TRUE(b->wait_for([](const json& j) { return j.value("type", "") == "lease" && j["holder"].is_null(); }));
  EXPECT_TRUE(eventually([&] { return rig.station.lease_lost_count() == 1; }));
  b->send({{"type", "lease"}, {"action", "take"}, {"id", 2}});
  auto r = b->wait_reply(2);
  ASSERT_TRUE(r);
  EXPECT_TRUE((*r)["ok"].get<bool>());
}

TEST(WebServerWs, SilentHolderTimesOutAndHeartbeatsKeepIt) {
  ServerOptions o;
  o.lease_timeout = 200ms;
  Rig rig(o);
  auto a = rig.client();
  a->send({{"type", "lease"}, {"action", "take"}, {"id", 1}});
  ASSERT_TRUE(a->wait_reply(1));
  for (int i = 0; i < 8; ++i) {  // 400 ms of heartbeats every 50 ms: still the holder
    std::this_thread::sleep_for(50ms);
    a->send({{"type", "heartbeat"}, {"id", 100 + i}});
  }
  ASSERT_TRUE(a->wait_reply(107));
  EXPECT_EQ(rig.station.lease_lost_count(), 0);
  EXPECT_EQ(a->count([](const json& j) { return j.value("type", "") == "lease" && j["holder"].is_null(); }), 0U);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_TRUE(a->wait_for([](const json& j) { return j.value("type", "") == "lease" && j["holder"].is_null(); }, 1000ms));
  const auto dt = std::chrono::steady_clock::now() - t0;
  EXPECT_GT(dt, 100ms);
  EXPECT_TRUE(eventually([&] { return rig.station.lease_lost_count() == 1; }));
  a->send({{"type", "joint_target"}, {"deg", {0, 0, 0, 0, 0, 0}}, {"id", 2}});
  auto r = a->wait_reply(2);
  ASSERT_TRUE(r);
  EXPECT_EQ((*r)["code"], "no_lease");
}

TEST(WebServerWs, OnlyTheHolderIsForwardedButEstopFromAnyone) {
  Rig rig;
  auto holder = rig.client();
  auto other = rig.client();
  other->send({{"type", "joint_target"}, {"deg", {1, 2, 3, 4, 5, 6}}, {"id", "o1"}});
  auto r = other->wait_reply("o1");
  ASSERT_TRUE(r);
  EXPECT_FALSE((*r)["ok"].get<bool>());
  EXPECT_EQ((*r)["code"], "no_lease");
  EXPECT_TRUE((*r)["error"].is_string());

  holder->send({{"type", "lease"}, {"action", "take"}, {"id", 0}});
  ASSERT_TRUE(holder->wait_reply(0));
  other->send({{"type", "arm"}, {"id", "o2"}});
  r = other->wait_reply("o2");
  ASSERT_TRUE(r);
  EXPECT_EQ((*r)["code"], "no_lease");
  holder->send({{"type", "joint_target"}, {"deg", {1, 2, 3, 4, 5, 6}}, {"id", "h1"}});
  r = holder->wait_reply("h1");
  ASSERT_TRUE(r);
  EXPECT_TRUE((*r)["ok"].get<bool>());
  EXPECT_EQ((*r)["handled"], "joint_target");

  other->send({{"type", "estop"}, {"id", "e1"}});
  r = other->wait_reply("e1");
  ASSERT_TRUE(r);
  EXPECT_TRUE((*r)["ok"].get<bool>());
  EXPECT_TRUE((*r)["latched"].get<bool>());  // answered by the server once latched (StationApi::estop_now)
  other->send({{"type", "sessions"}, {"id", "s1"}});  // read-only queries need no lease
  r = other->wait_reply("s1");
  ASSERT_TRUE(r);
  EXPECT_EQ((*r)["handled"], "sessions");

  const auto handled = rig.station.handled();
  ASSERT_EQ(handled.size(), 3U);
  EXPECT_EQ(handled[0]["type"], "joint_target");
  EXPECT_EQ(handled[0]["id"], "h1");
  EXPECT_EQ(handled[1]["type"], "estop");
  EXPECT_EQ(rig.station.handled_count("arm"), 0U);
}

TEST(WebServerWs, BadMessagesAreRepliedToAndTheConnectionStays) {
  ServerOptions o;
  o.max_message_bytes = 1024;
  Rig rig(o);
  auto c = rig.client();
  for (const auto& bad : std::vector<std::string>{"{not json", "[1,2,3]", "\"text\"", "{\"id\":1}", "{\"type\":5}", "{\"type\":\"x\",\"id\":{}}",
                                "{\"type\":\"heartbeat\",\"pad\":\"" + std::string(5000, 'p') + "\"}"}) {
    c->clear();
    c->send_text(bad);
    auto r = c->wait_type("reply");
    ASSERT_TRUE(r) << bad.substr(0, 40);
    EXPECT_FALSE((*r)["ok"].get<bool>());
    EXPECT_EQ((*r)["code"], "bad_message") << bad.substr(0, 40);
  }
  c->send({{"type", "heartbeat"}, {"id", 42}});
  auto r = c->wait_reply(42);
  ASSERT_TRUE(r);
  EXPECT_TRUE((*r)["ok"].get<bool>());
  EXPECT_FALSE(c->closed());
  EXPECT_EQ(rig.station.handled().size(), 0U);
  EXPECT_GE(rig.server->counters().errors, 7U);
}

TEST(WebServerWs, RepliesCarryTheIdAndKeepTheOrder) {
  Rig rig;  // 40 messages against max_pending_per_client = 16: reading pauses and resumes
  auto c = rig.client();
  c->send({{"type", "lease"}, {"action", "take"}, {"id", "take"}});
  ASSERT_TRUE(c->wait_reply("take"));
  for (int i = 0; i < 40; ++i) c->send({{"type", "joint_jog"}, {"deg_s", {i, 0, 0, 0, 0, 0}}, {"id", i}});
  c->send({{"type", "stop"}});  // no id: the reply has none
  for (int i = 0; i < 40; ++i) {
    auto r = c->wait_reply(i);
    ASSERT_TRUE(r) << i << ": handled " << rig.station.handled().size();
    EXPECT_EQ((*r)["n"], i + 1);  // the fake numbers what it handled: arrival order
  }
  auto no_id = c->wait_for([](const json& j) { return j.value("handled", "") == "stop"; });
  ASSERT_TRUE(no_id);
  EXPECT_FALSE(no_id->contains("id"));
  const auto handled = rig.station.handled();
  ASSERT_EQ(handled.size(), 41U);
  for (int i = 0; i < 40; ++i) EXPECT_EQ(handled[static_cast<std::size_t>(i)]["deg_s"][0], i);
}

// --- pushes -------------------------------------------------------------------------------------

TEST(WebServerPush, StatesArriveAtTheRateWithTheLease) {
  Rig rig;  // 50 Hz
  auto a = rig.client();
  auto b = rig.client();
  a->send({{"type", "lease"}, {"action", "take"}, {"id", 1}});
  ASSERT_TRUE(a->wait_reply(1));
  std::this_thread::sleep_for(100ms);
  a->clear();
  b->clear();
  std::this_thread::sleep_for(1000ms);
  const auto na = a->count_type("state"), nb = b->count_type("state");
  EXPECT_GE(na, 35U);
  EXPECT_LE(na, 60U);
  EXPECT_GE(nb, 35U);
  auto sa = a->wait_type("state");
  auto sb = b->wait_type("state");
  ASSERT_TRUE(sa && sb);
  EXPECT_TRUE((*sa)["lease"]["you"].get<bool>());
  EXPECT_FALSE((*sb)["lease"]["you"].get<bool>());
  EXPECT_EQ((*sa)["lease"]["holder"], (*sb)["lease"]["holder"]);
  EXPECT_TRUE((*sa)["seq"].is_number());
}

TEST(WebServerPush, SceneChangesArePushed) {
  Rig rig;
  auto c = rig.client();
  rig.station.set_scene({{"version", 1}, {"items", {{{"id", "s1"}, {"kind", "keep_out_sphere"}}}}});
  auto s = c->wait_type("scene");
  ASSERT_TRUE(s);
  EXPECT_EQ((*s)["scene"]["items"][0]["id"], "s1");
}

// A client that never reads: its socket fills, its states are skipped (one pending at most),
// and the other client keeps getting states at the rate.
TEST(WebServerPush, ANonReadingClientIsSkippedNotBuffered) {
  ServerOptions o;
  o.telemetry_hz = 100;
  FakeStationApi::Options so;
  so.pad_bytes = 128 * 1024;
  Rig rig(o, so);
  auto good = rig.client();

  telearm::testing::net::io_context ioc;
  telearm::testing::tcp::socket sock(ioc);
  sock.open(telearm::testing::tcp::v4());
  sock.set_option(telearm::testing::net::socket_base::receive_buffer_size(4096));
  sock.connect({telearm::testing::net::ip::make_address("127.0.0.1"), rig.port});
  telearm::testing::websocket::stream<telearm::testing::tcp::socket> stuck(std::move(sock));
  stuck.handshake(telearm::testing::host_header(rig.port), rig.ws_target());

  // Once the stuck client's socket is full, its states are skipped while the reading client
  // keeps getting them: both counted until 50 more of each (about 0.5 s at 100 Hz on an idle
  // machine; the deadline is for ASan on a loaded one).
  ASSERT_TRUE(eventually([&] { return rig.server->counters().states_skipped > 0; }, 10000ms)) << "the stuck client's socket never filled";
  good->clear();
  const auto skipped0 = rig.server->counters().states_skipped;
  EXPECT_TRUE(eventually([&] { return rig.server->counters().states_skipped > skipped0 + 50; }, 20000ms))
      << "the stuck client's states are skipped: " << rig.server->counters().states_skipped - skipped0;
  EXPECT_TRUE(eventually([&] { return good->count_type("big") >= 50U; }, 20000ms))
      << "the reading client still gets states: " << good->count_type("big");
  EXPECT_EQ(rig.server->counters().clients, 2U);
}

// The same client flooding requests overflows its bounded reply queue and is closed.
TEST(WebServerPush, ANonReadingClientFloodingRequestsIsClosed) {
  ServerOptions o;
  o.telemetry_hz = 100;
  o.max_send_queue = 16;
  FakeStationApi::Options so;
  so.pad_bytes = 128 * 1024;
  Rig rig(o, so);
  auto good = rig.client();
  telearm::testing::net::io_context ioc;
  telearm::testing::tcp::socket sock(ioc);
  sock.open(telearm::testing::tcp::v4());
  sock.set_option(telearm::testing::net::socket_base::receive_buffer_size(4096));
  sock.connect({telearm::testing::net::ip::make_address("127.0.0.1"), rig.port});
  telearm::testing::websocket::stream<telearm::testing::tcp::socket> stuck(std::move(sock));
  stuck.handshake(telearm::testing::host_header(rig.port), rig.ws_target());
  std::this_thread::sleep_for(300ms);  // its socket is full by now
  for (int i = 0; i < 100; ++i) stuck.write(telearm::testing::net::buffer(std::string(R"({"type":"heartbeat"})")));
  EXPECT_TRUE(eventually([&] { return rig.server->counters().clients == 1U; }, 3000ms));
  good->clear();
  std::this_thread::sleep_for(300ms);
  EXPECT_GE(good->count_type("big"), 5U);
  EXPECT_FALSE(good->closed());
}

// --- limits and timeouts -------------------------------------------------------------------------

TEST(WebServerLimits, ConnectionsOverTheLimitGet503AndTheServerRecovers) {
  ServerOptions o;
  o.max_connections = 4;
  o.max_connections_per_address = 100;
  o.header_timeout = 30s;  // the idle ones stay for the whole test
  Rig rig(o);
  auto ws = rig.client();  // a WebSocket holds a connection too
  std::vector<std::unique_ptr<Raw>> idle;
  for (int i = 0; i < 3; ++i) idle.push_back(std::make_unique<Raw>(rig.port));
  ASSERT_TRUE(eventually([&] { return rig.server->counters().connections == 4U; })) << rig.server->counters().connections;
  for (int i = 0; i < 5; ++i) {
    Raw extra(rig.port);
    ASSERT_TRUE(extra.ok());
    const std::string r = extra.read_until_close(3000ms);
    EXPECT_TRUE(extra.closed()) << i;
    EXPECT_EQ(status_of(r), 503U) << r;
    EXPECT_NE(r.find("Retry-After: 1"), std::string::npos) << r;
    EXPECT_NE(r.find("4 open (max_connections)"), std::string::npos) << r;
  }
  EXPECT_EQ(rig.server->counters().connections_refused, 5U);
  EXPECT_EQ(rig.server->counters().connections, 4U);
  WsClient refused;
  EXPECT_NE(refused.connect(rig.port, rig.ws_target()), 101U);  // an authenticated client too, while full
  ws->send({{"type", "heartbeat"}, {"id", 1}});  // the open WebSocket is unaffected
  EXPECT_TRUE(ws->wait_reply(1));
  idle.clear();
  ASSERT_TRUE(eventually([&] { return rig.server->counters().connections == 1U; })) << rig.server->counters().connections;
  auto again = rig.client();
  again->send({{"type", "heartbeat"}, {"id", 2}});
  EXPECT_TRUE(again->wait_reply(2));
  ws.reset();
  again.reset();
  EXPECT_TRUE(eventually([&] { return rig.server->counters().connections == 0U; })) << rig.server->counters().connections;
}

TEST(WebServerLimits, ThePerAddressLimitCountsEachClientAddress) {
  ServerOptions o;
  o.max_connections = 100;
  o.max_connections_per_address = 2;
  o.header_timeout = 30s;
  Rig rig(o);
  Raw a(rig.port), b(rig.port);
  ASSERT_TRUE(eventually([&] { return rig.server->counters().connections == 2U; }));
  Raw c(rig.port);
  const std::string r = c.read_until_close(3000ms);
  EXPECT_EQ(status_of(r), 503U) << r;
  EXPECT_NE(r.find("from 127.0.0.1: 2 open (max_connections_per_address)"), std::string::npos) << r;
  // Another client address (127.0.0.2 is loopback too) is not limited by 127.0.0.1's connections.
  Raw d(rig.port, "127.0.0.1", "127.0.0.2");
  ASSERT_TRUE(d.ok());
  ASSERT_TRUE(d.send(raw_get("/api/welcome?token=" + kToken, "Host: 127.0.0.1:" + std::to_string(rig.port) + "\r\n")));
  EXPECT_EQ(status_of(d.read_response()), 200U);
  EXPECT_EQ(rig.server->counters().connections_refused, 1U);
}

namespace {
std::size_t open_fds() {
  std::size_t n = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator("/proc/self/fd")) ++n;
  return n;
}
double cpu_seconds() {
  rusage u{};
  ::getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) + 1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}
// RLIMIT_NOFILE lowered for the scope, and the fds that fill the table up to it.
struct FdTableFull {
  explicit FdTableFull(rlim_t limit) {
    ::getrlimit(RLIMIT_NOFILE, &saved);
    rlimit low = saved;
    low.rlim_cur = limit;
    lowered = ::setrlimit(RLIMIT_NOFILE, &low) == 0;
    const int null_fd = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
    if (null_fd >= 0) fillers.push_back(null_fd);
    for (int fd; null_fd >= 0 && (fd = ::dup(null_fd)) >= 0;) fillers.push_back(fd);
    full = errno == EMFILE;
  }
  void release() {
    for (const int fd : fillers) ::close(fd);
    fillers.clear();
    ::setrlimit(RLIMIT_NOFILE, &saved);
  }
  ~FdTableFull() { release(); }
  rlimit saved{};
  bool lowered = false, full = false;
  std::vector<int> fillers;
};
}  // namespace

// At the file-descriptor limit a connection waits in the backlog and every accept fails with
// EMFILE: the server waits between tries (50 ms doubling to 1 s) instead of spinning, and serves
// the connection once descriptors are free again.
TEST(WebServerLimits, AtTheFdLimitAcceptBacksOffAndRecovers) {
#if defined(__has_feature)
#if __has_feature(address_sanitizer)
  // The sanitizers' own runtime needs descriptors (UBSan's type checks read /proc at the limit
  // and report a false "not an object of type" on std::thread's state): Release runs this.
  GTEST_SKIP() << "not under the sanitizers: their runtime needs free descriptors";
#endif
#endif
  ServerOptions o;
  o.telemetry_hz = 1;
  Rig rig(o);
  Raw waiting;  // its descriptor exists before the table is filled
  ASSERT_TRUE(waiting.ok());
  FdTableFull table(static_cast<rlim_t>(open_fds() + 16));
  ASSERT_TRUE(table.lowered && table.full) << "could not fill the descriptor table (" << table.fillers.size() << " fillers)";
  ASSERT_TRUE(waiting.connect_to(rig.port));  // handshake done by the kernel; accept() has no fd for it
  ASSERT_TRUE(eventually([&] { return rig.server->counters().accept_errors >= 1U; }, 3000ms));
  const auto errors0 = rig.server->counters().accept_errors;
  const double cpu0 = cpu_seconds();
  const auto t0 = std::chrono::steady_clock::now();
  // The measurement interval (no condition to wait for: nothing should happen in it).
  std::this_thread::sleep_for(1000ms);
  const double cpu_s = cpu_seconds() - cpu0;
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const auto retries = rig.server->counters().accept_errors - errors0;
  EXPECT_LT(cpu_s, 0.2 * wall_s) << "the process used " << cpu_s << " s of CPU in " << wall_s << " s at the fd limit";
  EXPECT_LE(retries, 8U) << "accept retried " << retries << " times in " << wall_s << " s";
  EXPECT_GE(retries, 1U) << "accept stopped trying";
  // (Not checked: that the waiting connection stayed unaccepted. A descriptor another thread of
  // this process frees for a moment lets one accept through, which is what the server should do.)
  table.release();
  // Within the back-off (at most 1 s) the waiting connection is accepted and served.
  ASSERT_TRUE(waiting.send(raw_get("/api/welcome?token=" + kToken, "Host: 127.0.0.1:" + std::to_string(rig.port) + "\r\n")));
  EXPECT_EQ(status_of(waiting.read_response(5000ms)), 200U);
  auto c = rig.client();
  c->send({{"type", "heartbeat"}, {"id", 1}});
  EXPECT_TRUE(c->wait_reply(1));
}

TEST(WebServerLimits, SilentAndIdleConnectionsAreClosedAfterTheHeaderTimeout) {
  EXPECT_LE(ServerOptions{}.header_timeout, 5000ms);
  ServerOptions o;
  o.header_timeout = 300ms;
  Rig rig(o);
  // Connected, sends nothing.
  Raw silent(rig.port);
  auto t0 = std::chrono::steady_clock::now();
  EXPECT_TRUE(silent.wait_closed(3000ms));
  auto dt = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(dt, 250ms) << "closed before the timeout";
  EXPECT_TRUE(eventually([&] { return rig.server->counters().timeouts >= 1U; }));
  // Keep-alive: one request answered, then idle.
  Raw ka(rig.port);
  ASSERT_TRUE(ka.send(raw_get("/api/welcome?token=" + kToken, "Host: 127.0.0.1:" + std::to_string(rig.port) + "\r\n")));
  const auto r = ka.read_response();
  ASSERT_EQ(status_of(r), 200U);
  EXPECT_EQ(r.find("Connection: close"), std::string::npos);
  t0 = std::chrono::steady_clock::now();
  EXPECT_TRUE(ka.wait_closed(3000ms));
  EXPECT_GE(std::chrono::steady_clock::now() - t0, 250ms);
  // A header dribbled a byte at a time never completes: closed all the same.
  Raw slow(rig.port);
  ASSERT_TRUE(slow.send("GET / HTTP/1.1\r\n"));
  t0 = std::chrono::steady_clock::now();
  bool closed = false;
  while (!closed && std::chrono::steady_clock::now() - t0 < 3000ms) {
    slow.send("X");
    closed = slow.wait_closed(50ms);
  }
  dt = std::chrono::steady_clock::now() - t0;
  EXPECT_TRUE(closed);
  EXPECT_LT(dt, 2000ms);
  // Connections still work.
  EXPECT_EQ(http_get(rig.port, "/?token=" + kToken).status, 200U);
}

TEST(WebServerLimits, OversizedRequestsGet413And431NotAReset) {
  Rig rig;
  const std::string host = "Host: 127.0.0.1:" + std::to_string(rig.port) + "\r\n";
  {
    Raw c(rig.port);
    ASSERT_TRUE(c.send("POST /api/welcome?token=" + kToken + " HTTP/1.1\r\n" + host + "Content-Length: 100000\r\n\r\n" +
                       std::string(100000, 'b')));
    const std::string r = c.read_until_close(3000ms);
    EXPECT_TRUE(c.closed());
    EXPECT_EQ(status_of(r), 413U) << r.substr(0, 200);
    EXPECT_NE(r.find("Connection: close"), std::string::npos) << r;
    EXPECT_NE(body_of(r).find("larger than 16384 bytes"), std::string::npos) << r;
  }
  {
    Raw c(rig.port);  // chunked: the size is only known while reading
    std::string chunks;
    for (int i = 0; i < 8; ++i) chunks += "1000\r\n" + std::string(4096, 'c') + "\r\n";
    ASSERT_TRUE(c.send("POST /x?token=" + kToken + " HTTP/1.1\r\n" + host + "Transfer-Encoding: chunked\r\n\r\n" + chunks + "0\r\n\r\n"));
    EXPECT_EQ(status_of(c.read_until_close(3000ms)), 413U);
  }
  {
    Raw c(rig.port);
    ASSERT_TRUE(c.send("GET /?token=" + kToken + " HTTP/1.1\r\n" + host + "X-Pad: " + std::string(20000, 'h') + "\r\n\r\n"));
    const std::string r = c.read_until_close(3000ms);
    EXPECT_TRUE(c.closed());
    EXPECT_EQ(status_of(r), 431U) << r.substr(0, 200);
    EXPECT_NE(r.find("Connection: close"), std::string::npos) << r;
    EXPECT_NE(body_of(r).find("header larger than 16384 bytes"), std::string::npos) << r;
  }
  {
    Raw c(rig.port);
    ASSERT_TRUE(c.send("GARBAGE\r\n\r\n"));
    const std::string r = c.read_until_close(3000ms);
    EXPECT_EQ(status_of(r), 400U) << r;
    EXPECT_NE(body_of(r).find("malformed HTTP request"), std::string::npos) << r;
  }
  // Within the limits the request is read and answered on its merits.
  const auto small = raw_request(rig.port, "POST /api/welcome?token=" + kToken + " HTTP/1.1\r\n" + host + "Content-Length: 100\r\n\r\n" +
                                               std::string(100, 'b'));
  EXPECT_EQ(status_of(small), 405U);
  EXPECT_EQ(status_of(raw_request(rig.port, raw_get("/?token=" + kToken, host + "X-Pad: " + std::string(8000, 'h') + "\r\n"))), 200U);
}

// --- shutdown -----------------------------------------------------------------------------------

TEST(WebServerLifecycle, StopWithClientsConnectedIsPrompt) {
  Rig rig;
  auto a = rig.client();
  auto b = rig.client();
  a->send({{"type", "lease"}, {"action", "take"}, {"id", 1}});
  ASSERT_TRUE(a->wait_reply(1));
  // A raw, idle HTTP keep-alive connection and a half-open socket that never sends anything.
  telearm::testing::net::io_context ioc;
  telearm::testing::tcp::socket idle(ioc);
  idle.connect({telearm::testing::net::ip::make_address("127.0.0.1"), rig.port});
  const auto t0 = std::chrono::steady_clock::now();
  rig.server->stop();
  const auto dt = std::chrono::steady_clock::now() - t0;
  EXPECT_LT(dt, 1000ms);
  EXPECT_TRUE(a->wait_closed(1000ms));
  EXPECT_TRUE(b->wait_closed(1000ms));
  EXPECT_EQ(rig.station.lease_lost_count(), 1);
  rig.server->stop();  // idempotent
  rig.server.reset();
}

TEST(WebServerLifecycle, ClientVanishingMidWriteIsHarmless) {
  ServerOptions o;
  o.telemetry_hz = 200;
  FakeStationApi::Options so;
  so.pad_bytes = 256 * 1024;
  Rig rig(o, so);
  for (int i = 0; i < 10; ++i) {
    auto c = std::make_unique<WsClient>();
    ASSERT_EQ(c->connect(rig.port, rig.ws_target()), 101U);
    std::this_thread::sleep_for(20ms);
    c.reset();  // mid-state-write
  }
  auto c = rig.client();
  c->send({{"type", "heartbeat"}, {"id", 1}});
  EXPECT_TRUE(c->wait_reply(1));
  EXPECT_TRUE(eventually([&] { return rig.server->counters().clients == 1U; }));
}

TEST(WebServerLifecycle, BindFailureThrows) {
  FakeStationApi st;
  Rig rig;
  ServerOptions o;
  o.port = rig.port;  // taken
  WebServer s(o, st);
  EXPECT_THROW(s.start(), std::runtime_error);
  ServerOptions bad;
  bad.listen = "not-an-address";
  WebServer s2(bad, st);
  EXPECT_THROW(s2.start(), std::runtime_error);
}

}  // namespace
