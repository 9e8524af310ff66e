// WebServer over real loopback sockets with a Beast client and a fake StationApi: access rules
// (token, cookie, Origin), static files, the control lease, forwarding, bad input, the state push
// and its latest-value behaviour with slow clients, and shutdown.
#include <gtest/gtest.h>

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

  std::this_thread::sleep_for(300ms);
  good->clear();
  const auto skipped0 = rig.server->counters().states_skipped;
  std::this_thread::sleep_for(1500ms);
  const auto c = rig.server->counters();
  EXPECT_GT(c.states_skipped, skipped0 + 50) << "the stuck client's states are skipped";
  EXPECT_EQ(c.clients, 2U);
  // ~150 states in 1.5 s on an idle machine; the bound is loose for ASan on a loaded one.
  EXPECT_GE(good->count_type("big"), 50U) << "the reading client still gets states";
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
