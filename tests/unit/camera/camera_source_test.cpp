// CameraSource against real FFmpeg sources: lavfi test graphs (the same libavdevice path a V4L2
// camera takes) and an `ffmpeg -f mpjpeg -listen 1` child serving MJPEG over HTTP. Images are
// checked by decoding them with libavcodec and comparing block colours with the lavfi frame
// decoded directly. Every wait has a deadline; the machine is busy.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <vector>

#include "ffmpeg_support.hpp"
#include "telearm/camera/camera_source.hpp"
#include "../../support/eventually.hpp"

namespace {

namespace cam = telearm::camera;
namespace ct = telearm::camera::testing;
using telearm::testing::eventually;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

std::int64_t unix_now_us() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// Waits for the next `n` frames (each newer than the last seen); fails the test at the deadline.
std::vector<std::shared_ptr<const cam::CameraFrame>> next_frames(const cam::CameraSource& cs, int n,
                                                                 std::chrono::milliseconds timeout) {
  std::vector<std::shared_ptr<const cam::CameraFrame>> out;
  const auto end = Clock::now() + timeout;
  std::uint64_t after = cs.latest() ? cs.latest()->seq : 0;
  while (static_cast<int>(out.size()) < n && Clock::now() < end) {
    if (!cs.wait_newer(after, std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now()))) break;
    auto f = cs.latest();
    out.push_back(f);
    after = f->seq;
  }
  EXPECT_EQ(static_cast<int>(out.size()), n) << "frames within " << timeout.count() << " ms; state "
                                             << cam::to_string(cs.stats().state) << ", last error '"
                                             << cs.stats().last_error << "'";
  return out;
}

// Keeps the frame with seq 1 (the source's first) from the on_frame callback, where latest() is
// the frame just published.
struct FirstFrame {
  std::mutex mu;
  std::shared_ptr<const cam::CameraFrame> frame;
  void attach(cam::CameraSource& cs) {
    cs.on_frame([this, &cs] {
      auto f = cs.latest();
      std::lock_guard lk(mu);
      if (!frame && f->seq == 1) frame = f;
    });
  }
  std::shared_ptr<const cam::CameraFrame> get() {
    std::lock_guard lk(mu);
    return frame;
  }
};

cam::CameraOptions lavfi(const std::string& graph) {
  cam::CameraOptions o;
  o.source = "lavfi:" + graph;
  return o;
}

TEST(CameraSource, LavfiFramesArriveInOrderAndDecodeToTheSourceImage) {
  const std::string graph = "testsrc2=size=640x480:rate=30";
  auto opt = lavfi(graph);
  opt.max_fps = 60;  // above the source rate: nothing skipped, so seq 1 is the graph's first frame
  FirstFrame first;  // before the source: it outlives the capture thread that calls into it
  cam::CameraSource cs(opt);
  first.attach(cs);
  cs.start();
  const auto frames = next_frames(cs, 10, 20s);
  ASSERT_EQ(frames.size(), 10u);
  for (std::size_t i = 1; i < frames.size(); ++i) {
    EXPECT_GT(frames[i]->seq, frames[i - 1]->seq);
    EXPECT_GT(frames[i]->captured, frames[i - 1]->captured);
    EXPECT_GT(frames[i]->capture_unix_us, frames[i - 1]->capture_unix_us);
  }
  const auto& last = frames.back();
  EXPECT_LT(std::abs(unix_now_us() - last->capture_unix_us), 5'000'000) << "capture time far from now";
  EXPECT_LT(Clock::now() - last->captured, 5s);
  EXPECT_EQ(last->width, 640);
  EXPECT_EQ(last->height, 480);
  const auto decoded = ct::decode_jpeg(last->jpeg);
  EXPECT_EQ(decoded.width, 640);
  EXPECT_EQ(decoded.height, 480);

  // The first frame against the same lavfi frame decoded directly: JPEG at quality 80 keeps block
  // colours within a few levels; a different pattern is far off (the comparison can fail).
  const auto f1 = first.get();
  ASSERT_TRUE(f1) << "no frame with seq 1 seen by on_frame";
  const auto mine = ct::decode_jpeg(f1->jpeg);
  const auto reference = ct::lavfi_first_frame(graph, 640, 480);
  EXPECT_LT(ct::max_block_mean_diff(mine, reference), 12.0);
  EXPECT_GT(ct::max_block_mean_diff(mine, ct::lavfi_first_frame("smptebars=size=640x480:rate=30", 640, 480)), 60.0);

  const auto s = cs.stats();
  EXPECT_EQ(s.state, cam::CameraState::kStreaming);
  EXPECT_GE(s.frames_encoded, 10u);
  EXPECT_EQ(s.frames_passed_through, 0u) << "raw lavfi frames must be encoded";
  EXPECT_GE(s.frames_captured, s.frames_encoded);
  EXPECT_GT(s.fps_measured, 0.0);
  EXPECT_EQ(s.width, 640);
  cs.stop();
  EXPECT_EQ(cs.stats().state, cam::CameraState::kStopped);
  EXPECT_TRUE(cs.latest()) << "the last frame stays after stop()";
}

TEST(CameraSource, LargerSourcesAreScaledToFitKeepingAspect) {
  struct Case {
    std::string size;
    int w, h;  // expected inside 640 x 480
  };
  for (const Case& c : {Case{"1280x720", 640, 360}, Case{"480x960", 240, 480}}) {
    SCOPED_TRACE(c.size);
    const std::string graph = "testsrc2=size=" + c.size + ":rate=30";
    auto opt = lavfi(graph);
    opt.max_fps = 60;
    FirstFrame first;  // before the source: it outlives the capture thread that calls into it
    cam::CameraSource cs(opt);
    first.attach(cs);
    cs.start();
    ASSERT_TRUE(eventually([&] { return first.get() != nullptr; }, 20000ms)) << cs.stats().last_error;
    const auto f1 = first.get();
    EXPECT_EQ(f1->width, c.w);
    EXPECT_EQ(f1->height, c.h);
    const auto mine = ct::decode_jpeg(f1->jpeg);
    ASSERT_EQ(mine.width, c.w);
    ASSERT_EQ(mine.height, c.h);
    EXPECT_LT(ct::max_block_mean_diff(mine, ct::lavfi_first_frame(graph, c.w, c.h)), 12.0);
  }
}

TEST(CameraSource, MaxFpsSkipsFramesOfAFasterSource) {
  auto opt = lavfi("testsrc2=size=320x240:rate=30");
  opt.max_fps = 5;
  cam::CameraSource cs(opt);
  cs.start();
  const auto frames = next_frames(cs, 11, 30s);
  ASSERT_EQ(frames.size(), 11u);
  cs.stop();  // no frame half-counted below
  const double span_s = std::chrono::duration<double>(frames.back()->captured - frames.front()->captured).count();
  const double fps = 10 / span_s;
  EXPECT_GT(fps, 3.5);
  EXPECT_LT(fps, 6.5);
  const auto s = cs.stats();
  const auto published = s.frames_encoded + s.frames_passed_through;
  EXPECT_GT(s.frames_skipped_rate, 3 * published) << "a 30 fps source at 5 fps skips about 5 of 6";
  EXPECT_GT(s.fps_measured, 3.5);
  EXPECT_LT(s.fps_measured, 6.5);
  EXPECT_EQ(s.frames_captured, published + s.frames_skipped_rate + s.frames_dropped_oversize + s.frames_failed);
}

TEST(CameraSource, FramesOverTheByteBoundAreDroppedAndCounted) {
  auto opt = lavfi("testsrc2=size=640x480:rate=30");
  opt.max_frame_bytes = 1024;  // testsrc2 at quality 80 is tens of KiB
  cam::CameraSource cs(opt);
  cs.start();
  ASSERT_TRUE(eventually([&] { return cs.stats().frames_dropped_oversize >= 3; }, 20000ms)) << cs.stats().last_error;
  const auto s = cs.stats();
  EXPECT_EQ(s.frames_encoded, 0u);
  EXPECT_EQ(cs.latest(), nullptr);
}

TEST(CameraSource, BadSourcesAndOptionsAreRefusedWithWhatWasExpected) {
  for (const std::string bad : {"", "video0", "/dev/video", "/dev/videoX", "/dev/sda", "rtsp://cam/stream",
                                "http://", "lavfi:", "file:///tmp/x.mjpeg"}) {
    SCOPED_TRACE(bad);
    cam::CameraOptions o;
    o.source = bad;
    try {
      cam::CameraSource cs(o);
      ADD_FAILURE() << "accepted";
    } catch (const std::invalid_argument& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find("expected /dev/videoN"), std::string::npos) << msg;
      EXPECT_NE(msg.find("lavfi:GRAPH"), std::string::npos) << msg;
      EXPECT_NE(msg.find("got '" + bad + "'"), std::string::npos) << msg;
    }
  }
  for (const std::string good : {"/dev/video0", "/dev/video12", "/dev/v4l/by-id/usb-cam-video-index0",
                                 "http://192.168.1.7:8080/?action=stream", "https://cam.local/mjpeg",
                                 "lavfi:testsrc2"}) {
    cam::CameraOptions o;
    o.source = good;
    EXPECT_NO_THROW(cam::CameraSource cs(o)) << good;
  }
  auto expect_refused = [](cam::CameraOptions o, const std::string& what) {
    o.source = "lavfi:testsrc2";
    try {
      cam::CameraSource cs(o);
      ADD_FAILURE() << "accepted " << what;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  cam::CameraOptions o;
  o.max_width = 0;
  expect_refused(o, "got 0 x 480");
  o = {};
  o.max_fps = 0;
  expect_refused(o, "max_fps must be > 0");
  o = {};
  o.jpeg_quality = 101;
  expect_refused(o, "jpeg_quality must be 1..100; got 101");
  o = {};
  o.max_frame_bytes = 10;
  expect_refused(o, "got 10");
  o = {};
  o.reconnect_max = 1ms;
  expect_refused(o, "initial <= max");
}

TEST(CameraSource, AnUnusableLavfiGraphFailsWithFfmpegsReason) {
  cam::CameraSource cs(lavfi("nosuchfilter_xyz=size=64x64"));
  cs.start();
  ASSERT_TRUE(eventually([&] { return cs.stats().state == cam::CameraState::kFailed; }, 10000ms))
      << cam::to_string(cs.stats().state);
  const auto err = cs.stats().last_error;
  EXPECT_NE(err.find("lavfi:nosuchfilter_xyz"), std::string::npos) << err;
  EXPECT_NE(err.find("No such filter"), std::string::npos) << err;
  cs.stop();
  EXPECT_EQ(cs.stats().state, cam::CameraState::kFailed) << "a failure stays visible after stop()";
}

TEST(CameraSource, ARefusedHttpSourceIsRetriedAndItsPasswordNeverShown) {
  const int port = ct::free_loopback_port();  // nobody listens there
  cam::CameraOptions opt;
  opt.source = "http://operator:s3cret@127.0.0.1:" + std::to_string(port) + "/video";
  opt.reconnect_initial = 10ms;
  opt.reconnect_max = 20ms;
  cam::CameraSource cs(opt);
  cs.start();
  ASSERT_TRUE(eventually([&] { return cs.stats().reconnects >= 3; }, 10000ms)) << cs.stats().last_error;
  const auto s = cs.stats();
  EXPECT_EQ(s.state, cam::CameraState::kReconnecting);
  EXPECT_NE(s.last_error.find("open http://***@127.0.0.1:" + std::to_string(port) + "/video"), std::string::npos)
      << s.last_error;
  EXPECT_NE(s.last_error.find("refused"), std::string::npos) << s.last_error;
  EXPECT_EQ(s.last_error.find("s3cret"), std::string::npos) << s.last_error;
  EXPECT_EQ(s.last_error.find("operator"), std::string::npos) << s.last_error;
  EXPECT_EQ(s.source, "http://***@127.0.0.1:" + std::to_string(port) + "/video");
}

TEST(CameraSource, OnFrameMustBeSetBeforeStart) {
  cam::CameraSource cs(lavfi("testsrc2=size=64x64:rate=5"));
  cs.start();
  EXPECT_THROW(cs.on_frame([] {}), std::logic_error);
}

TEST(CameraSource, MjpegOverHttpIsPassedThroughAndRecoversWhenTheServerComesBack) {
  const int port = ct::free_loopback_port();
  auto server = std::make_unique<ct::FfmpegMjpegServer>(port, "testsrc2=size=640x480:rate=30");
  ASSERT_TRUE(server->wait_listening(20s)) << "ffmpeg did not listen on " << port;
  cam::CameraOptions opt;
  opt.source = server->url();
  opt.max_fps = 60;
  opt.reconnect_initial = 50ms;
  opt.reconnect_max = 200ms;
  cam::CameraSource cs(opt);
  cs.start();
  const auto frames = next_frames(cs, 10, 20s);
  ASSERT_EQ(frames.size(), 10u);
  for (const auto& f : frames) {
    EXPECT_EQ(f->width, 640);
    EXPECT_EQ(f->height, 480);
  }
  const auto decoded = ct::decode_jpeg(frames.back()->jpeg);
  EXPECT_EQ(decoded.width, 640);
  EXPECT_EQ(decoded.height, 480);
  auto s = cs.stats();
  EXPECT_EQ(s.state, cam::CameraState::kStreaming);
  EXPECT_EQ(s.frames_encoded, 0u) << "MJPEG within the bounds must not be re-encoded";
  EXPECT_GE(s.frames_passed_through, 10u);
  EXPECT_EQ(s.reconnects, 0u);

  server->kill();
  ASSERT_TRUE(eventually([&] { return cs.stats().state == cam::CameraState::kReconnecting; }, 10000ms))
      << cam::to_string(cs.stats().state);
  EXPECT_FALSE(cs.stats().last_error.empty());
  // Still nobody listening: the reopen attempts are refused and counted.
  ASSERT_TRUE(eventually([&] { return cs.stats().reconnects >= 2; }, 10000ms));
  const auto seq_before = cs.latest()->seq;

  server = std::make_unique<ct::FfmpegMjpegServer>(port, "testsrc2=size=640x480:rate=30");
  ASSERT_TRUE(server->wait_listening(20s));
  ASSERT_TRUE(cs.wait_newer(seq_before, 20000ms)) << cs.stats().last_error;
  EXPECT_EQ(cs.stats().state, cam::CameraState::kStreaming);
  EXPECT_EQ(cs.stats().frames_encoded, 0u);
  cs.stop();
}

TEST(CameraSource, OversizedMjpegOverHttpIsScaledAndReencoded) {
  const int port = ct::free_loopback_port();
  ct::FfmpegMjpegServer server(port, "testsrc2=size=1280x720:rate=30");
  ASSERT_TRUE(server.wait_listening(20s));
  cam::CameraOptions opt;
  opt.source = server.url();
  opt.reconnect_initial = 50ms;
  cam::CameraSource cs(opt);
  cs.start();
  const auto frames = next_frames(cs, 3, 20s);
  ASSERT_EQ(frames.size(), 3u);
  const auto decoded = ct::decode_jpeg(frames.back()->jpeg);
  EXPECT_EQ(decoded.width, 640);
  EXPECT_EQ(decoded.height, 360);
  const auto s = cs.stats();
  EXPECT_EQ(s.frames_passed_through, 0u);
  EXPECT_GE(s.frames_encoded, 3u);
}

// A minimal MJPEG-over-HTTP camera on loopback: to each client, one multipart/x-mixed-replace
// response repeating the same JPEG about 30 times a second (a fake camera's own pacing).
class MultipartCamera {
 public:
  explicit MultipartCamera(std::string jpeg) : jpeg_(std::move(jpeg)) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof a;
    if (fd_ < 0 || ::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(fd_, 8) != 0 ||
        ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len) != 0)
      throw std::runtime_error("MultipartCamera: cannot listen on loopback");
    port_ = ntohs(a.sin_port);
    thread_ = std::thread([this] { serve(); });
  }
  ~MultipartCamera() {
    stop_ = true;
    ::shutdown(fd_, SHUT_RDWR);
    ::close(fd_);
    thread_.join();
  }
  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_) + "/?action=stream"; }

 private:
  bool send_all(int c, const std::string& data) {
    for (std::size_t off = 0; off < data.size();) {
      const ssize_t n = ::send(c, data.data() + off, data.size() - off, MSG_NOSIGNAL);
      if (n <= 0) return false;
      off += static_cast<std::size_t>(n);
    }
    return true;
  }
  void serve() {
    while (!stop_) {
      const int c = ::accept(fd_, nullptr, nullptr);
      if (c < 0) return;
      std::string request;
      char buf[1024];
      while (request.find("\r\n\r\n") == std::string::npos) {
        const ssize_t n = ::recv(c, buf, sizeof buf, 0);
        if (n <= 0) break;
        request.append(buf, static_cast<std::size_t>(n));
      }
      bool ok = send_all(c, "HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace;boundary=frame\r\n\r\n");
      const std::string part = "--frame\r\nContent-Type: image/jpeg\r\nContent-Length: " +
                               std::to_string(jpeg_.size()) + "\r\n\r\n" + jpeg_ + "\r\n";
      while (ok && !stop_) {
        ok = send_all(c, part);
        std::this_thread::sleep_for(33ms);
      }
      ::close(c);
    }
  }

  std::string jpeg_;
  int fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// The pass-through rule, byte for byte: a JPEG within every bound is published as sent; one
// without Huffman tables, or over max_frame_bytes, is decoded and encoded again.
TEST(CameraSource, PassThroughOnlyWhatFitsEveryBoundAndCarriesItsTables) {
  const auto image = ct::lavfi_first_frame("testsrc2=size=320x240:rate=30", 320, 240);
  const std::string sharp = ct::encode_jpeg(image, 2, true);  // large: best quality
  const std::string no_dht = ct::strip_huffman_tables(sharp);
  ASSERT_LT(no_dht.size(), sharp.size());
  ASSERT_EQ(ct::decode_jpeg(no_dht).width, 320) << "FFmpeg decodes DHT-less MJPEG with the standard tables";

  struct Case {
    std::string name;
    std::string sent;
    std::size_t max_frame_bytes;
    bool passed_through;
  };
  for (const Case& c : {Case{"fits", sharp, 512 * 1024, true}, Case{"no Huffman tables", no_dht, 512 * 1024, false},
                        Case{"over the byte bound", sharp, sharp.size() - 1, false}}) {
    SCOPED_TRACE(c.name);
    MultipartCamera camera(c.sent);
    cam::CameraOptions opt;
    opt.source = camera.url();
    opt.max_frame_bytes = c.max_frame_bytes;
    cam::CameraSource cs(opt);
    cs.start();
    const auto frames = next_frames(cs, 2, 20s);
    ASSERT_EQ(frames.size(), 2u);
    const auto& f = frames.back();
    const auto s = cs.stats();
    EXPECT_EQ(f->width, 320);
    EXPECT_EQ(f->height, 240);
    if (c.passed_through) {
      EXPECT_EQ(f->jpeg, c.sent) << "passed-through bytes must be the camera's own";
      EXPECT_EQ(s.frames_encoded, 0u);
    } else {
      EXPECT_NE(f->jpeg, c.sent);
      EXPECT_LE(f->jpeg.size(), c.max_frame_bytes);
      EXPECT_EQ(s.frames_passed_through, 0u);
      EXPECT_LT(ct::max_block_mean_diff(ct::decode_jpeg(f->jpeg), image), 12.0);
    }
  }
}

// A TCP server on loopback that accepts connections and never sends a byte.
class SilentServer {
 public:
  SilentServer() {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof a;
    if (fd_ < 0 || ::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(fd_, 8) != 0 ||
        ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len) != 0)
      throw std::runtime_error("SilentServer: cannot listen on loopback");
    port_ = ntohs(a.sin_port);
    thread_ = std::thread([this] {
      for (;;) {
        const int c = ::accept(fd_, nullptr, nullptr);
        if (c < 0) return;  // closed by the destructor
        std::lock_guard lk(mu_);
        clients_.push_back(c);
        ++accepted_;
      }
    });
  }
  ~SilentServer() {
    ::shutdown(fd_, SHUT_RDWR);
    ::close(fd_);
    thread_.join();
    for (int c : clients_) ::close(c);
  }
  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_) + "/stream"; }
  int accepted() const { return accepted_; }

 private:
  int fd_ = -1;
  int port_ = 0;
  std::thread thread_;
  std::mutex mu_;
  std::vector<int> clients_;
  std::atomic<int> accepted_{0};
};

TEST(CameraSource, StopReturnsPromptlyWhileTheSourceBlocks) {
  SilentServer server;
  cam::CameraOptions opt;
  opt.source = server.url();
  opt.stall_timeout = 60s;  // only stop() can end the wait
  {
    cam::CameraSource cs(opt);
    cs.start();
    ASSERT_TRUE(eventually([&] { return server.accepted() >= 1; }, 10000ms));
    EXPECT_EQ(cs.stats().state, cam::CameraState::kConnecting);
    const auto t0 = Clock::now();
    EXPECT_FALSE(cs.wait_newer(0, 200ms));
    EXPECT_GE(Clock::now() - t0, 200ms);
    const auto t1 = Clock::now();
    cs.stop();
    EXPECT_LT(Clock::now() - t1, 2s) << "stop() waited for the blocked source";
    EXPECT_EQ(cs.stats().state, cam::CameraState::kStopped);
    cs.start();  // restartable; the destructor must be just as prompt
    ASSERT_TRUE(eventually([&] { return server.accepted() >= 2; }, 10000ms));
  }
  SUCCEED();
}

TEST(CameraSource, DestructorReturnsPromptlyWhileTheSourceBlocks) {
  SilentServer server;
  cam::CameraOptions opt;
  opt.source = server.url();
  opt.stall_timeout = 60s;
  auto cs = std::make_unique<cam::CameraSource>(opt);
  cs->start();
  ASSERT_TRUE(eventually([&] { return server.accepted() >= 1; }, 10000ms));
  const auto t0 = Clock::now();
  cs.reset();
  EXPECT_LT(Clock::now() - t0, 2s);
}

TEST(CameraSource, ASilentSourceIsReopenedAfterTheStallTimeout) {
  SilentServer server;
  cam::CameraOptions opt;
  opt.source = server.url();
  opt.stall_timeout = 300ms;
  opt.reconnect_initial = 20ms;
  opt.reconnect_max = 50ms;
  cam::CameraSource cs(opt);
  cs.start();
  ASSERT_TRUE(eventually([&] { return cs.stats().reconnects >= 2 && server.accepted() >= 3; }, 15000ms))
      << cs.stats().reconnects << " reconnects, " << server.accepted() << " accepted";
  const auto s = cs.stats();
  EXPECT_NE(s.last_error.find("no data from " + server.url() + " for 300 ms"), std::string::npos) << s.last_error;
  EXPECT_EQ(s.frames_captured, 0u);
}

}  // namespace
