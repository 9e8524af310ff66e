// The camera relay on /camera (docs/api.md "Camera") over real loopback sockets with Beast's
// client: the frame format (header length, JSON header, the JPEG bytes as published), at most two
// frames unacknowledged and then the newest, the status message, access (token, Origin), 404
// without a camera, and the welcome's camera entry. The feed here publishes JPEG files made by
// the ffmpeg command (a real encoder) so the bytes are real images; the capture library itself is
// tested in tests/unit/camera and the whole path in the browser tests.
#include <gtest/gtest.h>

#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <atomic>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>

#include "fake_station_api.hpp"
#include "telearm/server/camera_feed.hpp"
#include "telearm/server/web_server.hpp"
#include "ws_test_client.hpp"

namespace {

using namespace std::chrono_literals;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using nlohmann::json;
namespace fs = std::filesystem;

const std::string kToken = "0123456789abcdef0123456789abcdef";

// Frames published by the test, as a capture thread would.
class PublishedFeed : public telearm::server::CameraFeed {
 public:
  telearm::server::CameraFeedFrame latest() override {
    std::lock_guard lk(mu_);
    return frame_;
  }
  telearm::server::CameraFeedStatus status() override {
    std::lock_guard lk(mu_);
    telearm::server::CameraFeedStatus s;
    s.state = state_;
    s.source = "test";
    return s;
  }
  void publish(std::shared_ptr<const std::string> jpeg) {
    std::lock_guard lk(mu_);
    frame_.seq += 1;
    frame_.captured = std::chrono::steady_clock::now();
    frame_.capture_unix_us = std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
    frame_.width = 64;
    frame_.height = 48;
    frame_.jpeg = std::move(jpeg);
  }
  void set_state(std::string s) {
    std::lock_guard lk(mu_);
    state_ = std::move(s);
  }

 private:
  std::mutex mu_;
  telearm::server::CameraFeedFrame frame_;
  std::string state_ = "streaming";
};

// Ten distinct JPEG images from ffmpeg's test source (different frames of testsrc2).
std::vector<std::shared_ptr<const std::string>> jpegs() {
  static std::vector<std::shared_ptr<const std::string>> v;
  if (!v.empty()) return v;
  const fs::path d = fs::temp_directory_path() / ("telearm_camera_relay_" + std::to_string(::getpid()));
  fs::create_directories(d);
  const std::string cmd = "ffmpeg -loglevel error -y -f lavfi -i testsrc2=size=64x48:rate=10 -frames:v 10 " + (d / "f%02d.jpg").string();
  EXPECT_EQ(std::system(cmd.c_str()), 0);
  for (int i = 1; i <= 10; ++i) {
    char name[16];
    std::snprintf(name, sizeof name, "f%02d.jpg", i);
    std::ifstream in(d / name, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    v.push_back(std::make_shared<const std::string>(ss.str()));
  }
  fs::remove_all(d);
  return v;
}

struct Rig {
  explicit Rig(bool with_camera = true) {
    telearm::server::ServerOptions o;
    o.port = 0;
    o.token = kToken;
    server = std::make_unique<telearm::server::WebServer>(o, station);
    if (with_camera) server->set_camera(&feed);
    port = server->start();
  }
  telearm::testing::FakeStationApi station;
  PublishedFeed feed;
  std::unique_ptr<telearm::server::WebServer> server;
  unsigned short port = 0;
};

struct CameraClient {
  net::io_context ioc;
  websocket::stream<beast::tcp_stream> ws{ioc};
  beast::error_code connect(unsigned short port, const std::string& target, const std::string& origin = "") {
    beast::get_lowest_layer(ws).expires_after(10s);
    beast::get_lowest_layer(ws).connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), port));
    if (!origin.empty()) ws.set_option(websocket::stream_base::decorator([origin](websocket::request_type& r) { r.set(beast::http::field::origin, origin); }));
    beast::error_code ec;
    ws.handshake("127.0.0.1:" + std::to_string(port), target, ec);
    return ec;
  }
  struct Got {
    bool binary = false;
    json header;
    std::string jpeg;
    json text;
  };
  // Reads are asynchronous (Beast's stream timeouts apply to those only), with one read kept
  // pending between calls: nothing_within() may leave it running for the next read().
  beast::flat_buffer buf;
  bool pending = false, done = false;
  beast::error_code read_ec;
  bool run_read_for(std::chrono::milliseconds t) {
    if (!pending) {
      pending = true;
      done = false;
      ws.async_read(buf, [this](beast::error_code ec, std::size_t) {
        read_ec = ec;
        done = true;
      });
    }
    ioc.restart();
    const auto end = std::chrono::steady_clock::now() + t;
    while (!done && std::chrono::steady_clock::now() < end) ioc.run_for(10ms);
    return done;
  }
  Got read() {
    Got g;
    if (!run_read_for(10s) || read_ec) {
      ADD_FAILURE() << "no message within 10 s: " << read_ec.message();
      return g;
    }
    pending = false;
    const std::string s = beast::buffers_to_string(buf.data());
    buf.clear();
    g.binary = ws.got_binary();
    if (!g.binary) {
      g.text = json::parse(s);
      return g;
    }
    const std::uint32_t n = (std::uint32_t(std::uint8_t(s[0])) << 24) | (std::uint32_t(std::uint8_t(s[1])) << 16) |
                            (std::uint32_t(std::uint8_t(s[2])) << 8) | std::uint32_t(std::uint8_t(s[3]));
    g.header = json::parse(s.substr(4, n));
    g.jpeg = s.substr(4 + n);
    return g;
  }
  Got read_frame() {
    for (int i = 0; i < 10; ++i) {
      Got g = read();
      if (g.binary || g.text.is_null()) return g;
    }
    return {};
  }
  bool nothing_within(std::chrono::milliseconds t) { return !run_read_for(t); }
  void ack(std::uint64_t seq) { ws.write(net::buffer(json({{"ack", seq}}).dump())); }
};

TEST(CameraRelay, FramesCarryTheirHeaderAndBytesAndAtMostTwoWaitForAnAck) {
  Rig rig;
  const auto images = jpegs();
  ASSERT_EQ(images.size(), 10U);
  rig.feed.publish(images[0]);
  CameraClient c;
  ASSERT_FALSE(c.connect(rig.port, "/camera?token=" + kToken));
  const auto status = c.read();
  ASSERT_FALSE(status.binary);
  EXPECT_EQ(status.text["type"], "camera_status");
  EXPECT_EQ(status.text["state"], "streaming");
  auto f1 = c.read_frame();
  EXPECT_EQ(f1.header["seq"], 1);
  EXPECT_EQ(f1.header["width"], 64);
  EXPECT_EQ(f1.jpeg, *images[0]);  // the published bytes, unchanged
  EXPECT_EQ(static_cast<unsigned char>(f1.jpeg[0]), 0xFF);
  EXPECT_EQ(static_cast<unsigned char>(f1.jpeg[1]), 0xD8);  // SOI
  EXPECT_GE(f1.header["age_at_send_ms"].get<double>(), 0);
  // Publish more without acknowledging: one more frame comes (two in flight), then nothing.
  for (int i = 1; i < 5; ++i) {
    rig.feed.publish(images[static_cast<std::size_t>(i)]);
    rig.server->camera_frame_ready();
  }
  const auto f2 = c.read_frame();
  EXPECT_GT(f2.header["seq"].get<int>(), 1);
  EXPECT_LE(f2.header["seq"].get<int>(), 5);
  for (int i = 5; i < 10; ++i) {
    rig.feed.publish(images[static_cast<std::size_t>(i)]);
    rig.server->camera_frame_ready();
  }
  EXPECT_TRUE(c.nothing_within(300ms));
  // One ack: the newest frame next (10), never the ones in between that were overtaken.
  c.ack(f1.header["seq"]);
  const auto f3 = c.read_frame();
  EXPECT_EQ(f3.header["seq"], 10);
  EXPECT_EQ(f3.jpeg, *images[9]);
  const auto until = std::chrono::steady_clock::now() + 5s;  // counted when the server's write completes
  while (rig.server->counters().camera_frames < 3 && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(5ms);
  EXPECT_EQ(rig.server->counters().camera_frames, 3U);
}

// What a page (or anyone with the token) may send on /camera: the ack of a frame in flight. The
// rest is answered with bad_message saying what was expected and what came, and the stream goes
// on; an absurd message closes the connection with 1009.
TEST(CameraRelay, AnythingButTheAckOfAFrameInFlightIsRefusedSayingWhatCameAndTheStreamGoesOn) {
  Rig rig;
  const auto images = jpegs();
  rig.feed.publish(images[0]);
  CameraClient c;
  ASSERT_FALSE(c.connect(rig.port, "/camera?token=" + kToken));
  EXPECT_EQ(c.read().text["state"], "streaming");
  const auto f1 = c.read_frame();
  ASSERT_EQ(f1.header["seq"], 1);
  auto refused = [&](const std::string& what, bool binary, const std::string& want) {
    c.ws.binary(binary);
    c.ws.write(net::buffer(what));
    c.ws.binary(false);
    const auto r = c.read();
    ASSERT_FALSE(r.binary) << what;
    EXPECT_EQ(r.text.value("type", ""), "reply") << r.text.dump();
    EXPECT_EQ(r.text.value("ok", true), false) << r.text.dump();
    EXPECT_EQ(r.text.value("code", ""), "bad_message") << r.text.dump();
    EXPECT_NE(r.text.value("error", "").find(want), std::string::npos) << what << " -> " << r.text.dump();
  };
  refused("hello", false, "camera: expected {\"ack\":SEQ} (SEQ the seq of a frame received), got 'hello'");
  refused(std::string("\x01\x02\x03", 3), true, "expected a text message {\"ack\":SEQ}, got a binary message of 3 bytes");
  refused(R"({"ack":"1"})", false, R"(got '{"ack":"1"}')");
  refused(R"({"ack":-1})", false, R"(got '{"ack":-1}')");
  refused(R"({"ack":1,"more":2})", false, "got '{\"ack\":1,\"more\":2}'");
  refused(R"([1])", false, "got '[1]'");
  refused(std::string(100, 'x'), false, "got '" + std::string(60, 'x') + "...'");
  refused(R"({"ack":99})", false, "ack for frame 99, which is not awaiting one (awaiting: 1)");
  // None of it acknowledged frame 1: with two in flight nothing more comes until a real ack.
  rig.feed.publish(images[1]);
  rig.server->camera_frame_ready();
  EXPECT_EQ(c.read_frame().header["seq"], 2);
  rig.feed.publish(images[2]);
  rig.server->camera_frame_ready();
  EXPECT_TRUE(c.nothing_within(300ms));
  c.ack(1);
  const auto f3 = c.read_frame();
  EXPECT_EQ(f3.header["seq"], 3);
  EXPECT_EQ(f3.jpeg, *images[2]);
  refused(R"({"ack":1})", false, "ack for frame 1, which is not awaiting one (awaiting: 3, 2)");

  refused(std::string(5000, ' '), false, "expected {\"ack\":SEQ} messages of at most 4096 bytes, got one of 5000 bytes");
  // Absurd: the connection is closed with 1009 (too big).
  c.ws.write(net::buffer(std::string(70000, ' ')));
  EXPECT_FALSE(c.run_read_for(10s) && !c.read_ec) << "the connection stayed open";
  EXPECT_EQ(c.ws.reason().code, websocket::close_code::too_big);
}

TEST(CameraRelay, StatusChangesAreSentAndAccessIsTheStations) {
  Rig rig;
  CameraClient c;
  ASSERT_FALSE(c.connect(rig.port, "/camera?token=" + kToken));
  EXPECT_EQ(c.read().text["state"], "streaming");
  rig.feed.set_state("reconnecting");
  const auto st = c.read();  // within the 1 s status round
  EXPECT_EQ(st.text["state"], "reconnecting");
  CameraClient no_token;
  EXPECT_EQ(no_token.connect(rig.port, "/camera"), websocket::error::upgrade_declined);
  CameraClient foreign;
  EXPECT_EQ(foreign.connect(rig.port, "/camera?token=" + kToken, "http://evil.example"), websocket::error::upgrade_declined);
  // The welcome names it.
  const auto w = telearm::testing::http_get(rig.port, "/api/welcome?token=" + kToken);
  EXPECT_EQ(json::parse(w.body)["camera"]["url"], "/camera");
}

TEST(CameraRelay, WithoutACameraThereIsNoEndpoint) {
  Rig rig(false);
  CameraClient c;
  EXPECT_EQ(c.connect(rig.port, "/camera?token=" + kToken), websocket::error::upgrade_declined);
  const auto w = telearm::testing::http_get(rig.port, "/api/welcome?token=" + kToken);
  EXPECT_TRUE(json::parse(w.body)["camera"].is_null());
}

}  // namespace
