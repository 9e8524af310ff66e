// The security and fault suite (label: security): each case replays an attack or a device
// failure found by probing `telearm run --robot avrsim` (the real firmware in simavr) and fails
// on any regression. Clients are real WebSocket / TCP connections on loopback; the device faults
// are real signals to the simulator process.
#include "running_station.hpp"

#include "big_recording.hpp"

#include <gtest/gtest.h>

#include <sys/socket.h>

#include <atomic>
#include <cmath>

namespace telearm::testing {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

json request(WsClient& c, json m, std::chrono::milliseconds timeout = 5s) {
  static std::atomic<int> next{1};
  const std::string id = "r" + std::to_string(next++);
  m["id"] = id;
  c.send(m);
  const auto r = c.wait_reply(id, timeout);
  return r ? *r : json{{"ok", false}, {"code", "test_timeout"}, {"error", "no reply to " + m.dump()}};
}

void ok(WsClient& c, const json& m) {
  const json r = request(c, m);
  ASSERT_TRUE(r.value("ok", false)) << m.dump() << " -> " << r.dump();
}

// The newest state this client has (waits for one if none arrived since the last call).
json newest_state(WsClient& c, std::chrono::milliseconds timeout = 2s) {
  std::optional<json> last = c.wait_type("state", timeout);
  while (auto more = c.wait_type("state", 0ms)) last = std::move(more);
  return last ? *last : json();
}

// Takes this client's states in the order they came until one satisfies pred; returns it (null
// on timeout). The states before it are consumed, so the next call looks only at later ones.
json wait_state(WsClient& c, const std::function<bool(const json&)>& pred, std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now());
    if (left.count() <= 0) return json();
    const auto s = c.wait_type("state", left);
    if (!s) return json();
    if (pred(*s)) return *s;
  }
}

json welcome_of(const RunningStation& st) {
  WsClient c;
  if (c.connect(st.port(), st.ws_target()) != 101) return json();
  const auto w = c.wait_type("welcome", 5s);
  return w ? *w : json();
}

// Joint angles (deg): home, with joint 0 at `q0`.
json joints_with(const json& welcome, double q0) {
  json deg = json::array();
  for (const json& j : welcome["model"]["joints"]) deg.push_back(j["home_deg"]);
  deg[0] = q0;
  return deg;
}

void take_lease_and_arm(WsClient& c) {
  ok(c, {{"type", "lease"}, {"action", "take"}});
  ok(c, {{"type", "arm"}});
}

TEST(Security, AnObserverCannotHoldOffTheEstopWithSessionsOnABigDatabase) {
  const std::string db = (std::filesystem::temp_directory_path() / ("telearm_security_big_" + std::to_string(::getpid()) + ".sqlite")).string();
  make_big_recording(db, 1000, "avrsim");
  {
    RunOptions o;
    o.db = db;
    RunningStation st(o);
    const json w = welcome_of(st);
    const double lo = w["model"]["joints"][0]["min_deg"].get<double>() + 5, hi = w["model"]["joints"][0]["max_deg"].get<double>() - 5;
    auto op = st.client(), observer = st.client(true), panel = st.client();
    take_lease_and_arm(*op);
    ok(*op, {{"type", "waypoints_set"}, {"waypoints", {{{"deg", joints_with(w, lo)}}, {{"deg", joints_with(w, hi)}}}}});
    ok(*op, {{"type", "play"}, {"speed", 2}});
    ASSERT_FALSE(wait_state(*panel, [](const json& s) { return s["state"] == "MOVING"; }, 5s).is_null());

    observer->send({{"type", "sessions"}, {"id", "s"}});
    std::this_thread::sleep_for(100ms);  // the attack's timing: the e-stop comes while `sessions` runs
    const auto t0 = Clock::now();
    panel->send({{"type", "estop"}, {"id", "e"}});
    const auto r = panel->wait_reply("e", 5s);
    const double latency_ms = ms_since(t0);
    ASSERT_TRUE(r) << "no e-stop reply";
    EXPECT_TRUE((*r)["ok"].get<bool>()) << r->dump();
    RecordProperty("estop_reply_ms", std::to_string(latency_ms));
    EXPECT_LT(latency_ms, 250) << "the e-stop waited for something";  // it was 15.8 s

    panel->clear();
    const json estopped = wait_state(*panel, [](const json& s) { return s["state"] == "ESTOP"; }, 1s);
    ASSERT_FALSE(estopped.is_null());
    const double q0 = estopped["q_measured_deg"][0].get<double>();
    // The arm stops: no state in the next 700 ms has joint 0 more than 2 deg away.
    EXPECT_TRUE(wait_state(*panel, [&](const json& s) { return std::abs(s["q_measured_deg"][0].get<double>() - q0) > 2; }, 700ms).is_null());
    const auto sessions = observer->wait_reply("s", 20s);
    ASSERT_TRUE(sessions);
    EXPECT_EQ((*sessions)["sessions"].size(), 1000u);
  }
  std::filesystem::remove(db);
}

TEST(Security, CommandsSentBeforeAnEstopCannotUndoIt) {
  RunningStation st;
  const json w = welcome_of(st);
  auto a = st.client(), b = st.client();
  take_lease_and_arm(*a);
  ok(*a, {{"type", "estop"}});
  ASSERT_FALSE(wait_state(*b, [](const json& s) { return s["state"] == "ESTOP" && s["device"]["status"] == "estop"; }, 3s).is_null());

  // A: sessions, reset, arm, joint_target back to back; B's e-stop 60 ms later.
  const json target = joints_with(w, 80);
  a->send({{"type", "sessions"}, {"id", "a1"}});
  a->send({{"type", "reset"}, {"id", "a2"}});
  a->send({{"type", "arm"}, {"id", "a3"}});
  a->send({{"type", "joint_target"}, {"deg", target}, {"id", "a4"}});
  std::this_thread::sleep_for(60ms);
  b->send({{"type", "estop"}, {"id", "b"}});
  const auto rb = b->wait_reply("b", 5s);
  ASSERT_TRUE(rb);
  EXPECT_TRUE((*rb)["ok"].get<bool>());
  for (const char* id : {"a1", "a2", "a3", "a4"}) {
    const auto r = a->wait_reply(id, 10s);
    ASSERT_TRUE(r) << id;
    if (!(*r)["ok"].get<bool>()) {
      EXPECT_TRUE((*r)["code"] == "voided" || (*r)["code"] == "bad_state") << r->dump();
    }
  }
  // Whatever ran before B's e-stop, the station ends e-stopped and stays so; the arm never
  // reaches the 80 deg target.
  b->clear();
  const json s = wait_state(*b, [](const json& x) { return x["state"] == "ESTOP"; }, 2s);
  ASSERT_FALSE(s.is_null());
  EXPECT_TRUE(wait_state(*b, [](const json& x) { return x["state"] != "ESTOP"; }, 1500ms).is_null()) << "the e-stop was undone";
  const json last = newest_state(*b);
  EXPECT_LT(last["q_measured_deg"][0].get<double>(), 70) << last["q_measured_deg"].dump();
  EXPECT_EQ(last["device"]["status"], "estop");
}

TEST(Security, AnArmWaitingForASilentDeviceDoesNotDelayTheEstop) {
  RunningStation st;
  auto a = st.client(), b = st.client();
  ok(*a, {{"type", "lease"}, {"action", "take"}});
  st.kill_simulator(SIGSTOP);  // the device goes silent: ARM is retransmitted, then times out
  a->send({{"type", "arm"}, {"id", "arm"}});
  std::this_thread::sleep_for(50ms);
  const auto t0 = Clock::now();
  b->send({{"type", "estop"}, {"id", "e"}});
  const auto r = b->wait_reply("e", 5s);
  const double latency_ms = ms_since(t0);
  ASSERT_TRUE(r);
  EXPECT_TRUE((*r)["ok"].get<bool>()) << r->dump();
  EXPECT_LT(latency_ms, 250) << "the e-stop waited for the arm";  // it was ~300 ms, after the arm
  EXPECT_EQ(a->count([](const json& j) { return j.value("id", json()) == "arm"; }), 0u) << "the arm finished first";
  b->clear();
  EXPECT_FALSE(wait_state(*b, [](const json& s) { return s["state"] == "ESTOP"; }, 1s).is_null());
  st.kill_simulator(SIGCONT);
  const auto arm = a->wait_reply("arm", 10s);
  ASSERT_TRUE(arm);
  EXPECT_FALSE((*arm)["ok"].get<bool>()) << arm->dump();
  // The device gets the ESTOP once it runs again, and nothing armed it.
  EXPECT_FALSE(wait_state(*b, [](const json& s) { return s["state"] == "ESTOP" && s["device"]["status"] == "estop"; }, 5s).is_null());
}

TEST(Security, AnEstopWithExtraFieldsOrAnObjectIdIsObeyed) {
  RunningStation st;
  auto a = st.client(), b = st.client();
  take_lease_and_arm(*a);
  const json id = {{"panel", 2}};
  b->send({{"type", "estop"}, {"reason", "pedal"}, {"id", id}, {"source", {1, 2, 3}}});
  const auto r = b->wait_for([&](const json& j) { return j.value("type", "") == "reply" && j.value("id", json()) == id; }, 5s);
  ASSERT_TRUE(r) << "no reply echoing the object id";
  EXPECT_TRUE((*r)["ok"].get<bool>()) << r->dump();
  EXPECT_FALSE(wait_state(*b, [](const json& s) { return s["state"] == "ESTOP" && s["device"]["status"] == "estop"; }, 3s).is_null());
  const auto confirmed = b->wait_type("estop_confirmed", 3s);
  ASSERT_TRUE(confirmed);
  EXPECT_TRUE((*confirmed)["ok"].get<bool>());
  EXPECT_EQ((*confirmed)["id"], id);
}

TEST(Security, TheSceneIsBounded) {
  RunningStation st;
  auto a = st.client();
  ok(*a, {{"type", "lease"}, {"action", "take"}});
  const json huge = request(*a, {{"type", "scene_add"}, {"item", {{"kind", "keep_out_sphere"}, {"center_mm", {0, 0, 100}}, {"radius_mm", 1e20}}}});
  EXPECT_FALSE(huge.value("ok", true));
  EXPECT_NE(huge.value("error", "").find("radius_mm"), std::string::npos) << huge.dump();
  const json far = request(*a, {{"type", "scene_add"}, {"item", {{"kind", "keep_out_box"}, {"min_mm", {0, 0, 0}}, {"max_mm", {1e12, 1, 1}}}}});
  EXPECT_FALSE(far.value("ok", true));
  EXPECT_NE(far.value("error", "").find("max_mm"), std::string::npos) << far.dump();
  int accepted = 0;
  json refused;
  for (int i = 0; i < 300 && refused.is_null(); ++i) {
    const json r = request(*a, {{"type", "scene_add"}, {"item", {{"kind", "keep_out_sphere"}, {"center_mm", {400, 400, 400 + i}}, {"radius_mm", 5}}}});
    if (r.value("ok", false))
      ++accepted;
    else
      refused = r;
  }
  EXPECT_EQ(accepted, 256);
  EXPECT_NE(refused.value("error", "").find("256"), std::string::npos) << refused.dump();
  const auto scene = a->wait_for([](const json& j) { return j.value("type", "") == "scene" || j.value("type", "") == "big"; }, 3s);
  EXPECT_TRUE(scene);
}

TEST(Security, TheSimulatorDyingIsLinkLostAtOnceAndItsPtyIsNeverReopened) {
  RunningStation st;
  const json w = welcome_of(st);
  auto a = st.client();
  take_lease_and_arm(*a);
  a->clear();
  const auto t0 = Clock::now();
  st.kill_simulator(SIGKILL);
  const json lost = wait_state(*a, [](const json& s) { return s["state"] == "LINK_LOST"; }, 3s);
  const double ms = ms_since(t0);
  ASSERT_FALSE(lost.is_null()) << "no LINK_LOST";
  RecordProperty("link_lost_ms", std::to_string(ms));
  EXPECT_LT(ms, 1000) << "the hang-up was not acted on (silence timeout is 2 s)";
  const json jog = request(*a, {{"type", "joint_jog"}, {"deg_s", joints_with(w, 10)}});
  EXPECT_FALSE(jog.value("ok", true)) << jog.dump();
  // It never connects again (the dead child's pty path may belong to another simulator later).
  const json other = wait_state(*a, [](const json& s) { return s["state"] != "LINK_LOST"; }, 2500ms);
  EXPECT_TRUE(other.is_null()) << other["state"] << " " << other["device"].dump();
  const json arm = request(*a, {{"type", "arm"}});
  EXPECT_FALSE(arm.value("ok", true)) << arm.dump();
}

// ---- the server's own bounds ---------------------------------------------------------------

int raw_connect(unsigned short port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

// Waits (bounded) until the peer closes fd: true if it did.
bool closed_by_peer(int fd, std::chrono::milliseconds timeout) {
  const auto until = Clock::now() + timeout;
  char buf[4096];
  while (Clock::now() < until) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 50) <= 0) continue;
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n <= 0) return true;
  }
  return false;
}

TEST(Security, IdleConnectionsAtTheFdLimitNeitherSpinNorLockOut) {
  RunOptions o;
  o.prefix = "prlimit --nofile=96:96";
  RunningStation st(o);
  std::vector<int> fds;
  for (int i = 0; i < 100; ++i) {
    const int fd = raw_connect(st.port());
    if (fd >= 0) fds.push_back(fd);
  }
  const double cpu0 = st.cpu_seconds();
  const auto t0 = Clock::now();
  std::this_thread::sleep_for(1500ms);  // measuring CPU use over an interval
  const double cpu_share = (st.cpu_seconds() - cpu0) / (ms_since(t0) / 1000);
  EXPECT_LT(cpu_share, 0.5) << "the accept loop spins";  // it was 1.0 (a whole core)
  for (int fd : fds) ::close(fd);
  // Once the idle ones are gone, a client gets in again.
  bool in = false;
  for (auto until = Clock::now() + 10s; !in && Clock::now() < until;) {
    WsClient c;
    in = c.connect(st.port(), st.ws_target()) == 101 && c.wait_type("welcome", 2s).has_value();
  }
  EXPECT_TRUE(in);
  EXPECT_TRUE(st.alive());
}

TEST(Security, UnauthenticatedConnectionsAreClosedWithinSeconds) {
  RunningStation st;
  const int fd = raw_connect(st.port());
  ASSERT_GE(fd, 0);
  const auto t0 = Clock::now();
  EXPECT_TRUE(closed_by_peer(fd, 15s));
  EXPECT_LT(ms_since(t0), 10000);  // it was 30 s
  ::close(fd);
}

std::string raw_exchange(unsigned short port, const std::string& request_text) {
  const int fd = raw_connect(port);
  if (fd < 0) return {};
  ::send(fd, request_text.data(), request_text.size(), MSG_NOSIGNAL);
  std::string out;
  char buf[4096];
  for (auto until = Clock::now() + 5s; Clock::now() < until;) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 50) <= 0) continue;
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n <= 0) break;
    out.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  return out;
}

int status_of(const std::string& response) {
  if (response.rfind("HTTP/1.1 ", 0) != 0) return 0;
  return std::atoi(response.c_str() + 9);
}

TEST(Security, HostOriginAndSizeChecks) {
  RunOptions o;
  o.extra_args = {"--model", std::string(TELEARM_TEST_DATA_DIR) + "/so101_class_meshes.urdf"};
  RunningStation st(o);
  const std::string p = std::to_string(st.port()), t = st.token();
  auto get = [&](const std::string& target, const std::string& headers) {
    return status_of(raw_exchange(st.port(), "GET " + target + " HTTP/1.1\r\n" + headers + "Connection: close\r\n\r\n"));
  };
  EXPECT_EQ(get("/api/welcome?token=" + t, "Host: 127.0.0.1:" + p + "\r\n"), 200);
  EXPECT_EQ(get("/api/welcome?token=" + t, "Host: localhost:" + p + "\r\n"), 200);
  // DNS rebinding: a foreign name that resolves here.
  EXPECT_GE(get("/api/welcome?token=" + t, "Host: evil.example:" + p + "\r\n"), 400);
  const std::string upgrade = "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n";
  EXPECT_EQ(status_of(raw_exchange(st.port(), "GET /ws?token=" + t + " HTTP/1.1\r\nHost: evil.example:" + p + "\r\n" + upgrade + "\r\n")) >= 400, true);
  EXPECT_EQ(status_of(raw_exchange(st.port(), "GET /ws?token=" + t + " HTTP/1.1\r\nHost: 127.0.0.1:" + p + "\r\nOrigin: http://127.0.0.1:" + p +
                                                  "\r\nOrigin: http://evil.example\r\n" + upgrade + "\r\n")),
            403);
  // Only mesh files under /meshes/.
  EXPECT_EQ(get("/meshes/meshes/gripper.stl?token=" + t, "Host: 127.0.0.1:" + p + "\r\n"), 200);
  EXPECT_EQ(get("/meshes/so101_class_meshes.urdf?token=" + t, "Host: 127.0.0.1:" + p + "\r\n"), 404);
  // Oversized requests are answered, not reset.
  EXPECT_EQ(get("/?token=" + t, "Host: 127.0.0.1:" + p + "\r\nX-Pad: " + std::string(64 * 1024, 'a') + "\r\n"), 431);
  const std::string body(64 * 1024, 'b');
  EXPECT_EQ(status_of(raw_exchange(st.port(), "POST /?token=" + t + " HTTP/1.1\r\nHost: 127.0.0.1:" + p + "\r\nContent-Length: " +
                                                  std::to_string(body.size()) + "\r\nConnection: close\r\n\r\n" + body)),
            413);
}

}  // namespace
}  // namespace telearm::testing
