// camera_source.hpp — capture from a camera into a latest-only JPEG slot (docs/camera.md).
//
// What it does: one capture thread opens the source through FFmpeg (libavformat + libavdevice):
// a V4L2 device (/dev/videoN, MJPEG asked for, YUYV and others accepted), an MJPEG-over-HTTP
// stream (multipart/x-mixed-replace, FFmpeg's mpjpeg demuxer) or a lavfi test graph. Each frame
// ends as one baseline JPEG no larger than max_width x max_height and max_frame_bytes:
//   - an MJPEG packet that already fits both bounds (and carries its Huffman tables) is passed
//     through as it came, without decoding;
//   - anything else is decoded, scaled to fit (aspect kept) and encoded with libavcodec's mjpeg
//     encoder (yuvj420p, jpeg_quality);
//   - frames arriving faster than max_fps are skipped, before decoding when the codec is
//     intra-only; a frame still over max_frame_bytes after encoding is dropped and counted.
// Frames go into a latest-only slot: never a queue, a slow reader simply sees a newer frame on
// its next look.
//
// Threads: the constructor only checks the options; start() starts the capture thread and returns
// at once; stop() (and the destructor) interrupt whatever FFmpeg call is blocked (FFmpeg's
// interrupt callback, polled about every 100 ms) and join. latest(), wait_newer() and stats() are
// thread-safe and hold a lock only to copy a pointer or a few counters.
//
// Errors: bad options throw std::invalid_argument at construction, naming what was expected and
// what came. A source failure never leaves the thread: it is recorded in stats().last_error and
// the source is reopened with exponential back-off (state kReconnecting); only a lavfi graph that
// cannot be opened (it would fail the same way every time) ends in kFailed.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

namespace telearm::camera {

struct CameraOptions {
  // /dev/videoN (or a /dev/v4l/by-id|by-path/ link), http://... or https://... (MJPEG over HTTP),
  // or lavfi:GRAPH (e.g. lavfi:testsrc2=size=640x480:rate=30).
  std::string source;
  int max_width = 640;
  int max_height = 480;
  double max_fps = 15;
  int jpeg_quality = 80;  // 1..100 as in libjpeg; mapped to the mjpeg encoder's qscale 31..2
  std::size_t max_frame_bytes = 512 * 1024;
  // Reopening a failed source: first wait, doubled after each failure up to the max; reset once
  // a frame has arrived.
  std::chrono::milliseconds reconnect_initial{250};
  std::chrono::milliseconds reconnect_max{5000};
  // Opening or reading that makes no progress for this long is a failure (a camera or server that
  // accepts and then never sends), so the source is reopened.
  std::chrono::milliseconds stall_timeout{5000};
};

enum class CameraState {
  kStopped,       // not started, or stopped
  kConnecting,    // first open of the source
  kStreaming,     // frames arriving
  kReconnecting,  // the source failed; waiting out the back-off or reopening
  kFailed,        // gave up for good (an unusable lavfi graph); last_error says why
};
const char* to_string(CameraState s);

struct CameraFrame {
  std::uint64_t seq = 0;             // 1, 2, ... for each published frame of this CameraSource
  std::int64_t capture_unix_us = 0;  // system clock when the frame was read from the source
  std::chrono::steady_clock::time_point captured;  // steady clock at the same moment
  int width = 0;
  int height = 0;
  std::string jpeg;  // one complete JPEG image (SOI .. EOI)
};

struct CameraStats {
  CameraState state = CameraState::kStopped;
  std::uint64_t frames_captured = 0;          // video packets read from the source
  std::uint64_t frames_passed_through = 0;    // published as the source's own JPEG bytes
  std::uint64_t frames_encoded = 0;           // published after decode + scale + encode
  std::uint64_t frames_skipped_rate = 0;      // skipped because they came faster than max_fps
  std::uint64_t frames_dropped_oversize = 0;  // still over max_frame_bytes after encoding
  std::uint64_t frames_failed = 0;            // could not be decoded or encoded
  std::uint64_t reconnects = 0;               // times the source was reopened after a failure
  std::uint64_t last_seq = 0;
  int width = 0;  // of the last published frame
  int height = 0;
  double fps_measured = 0;  // published frames per second over the last 2 s (0 when none)
  std::string last_error;   // the latest failure, kept after recovery ("" if none yet)
  std::string source;       // options().source as safe to show: an HTTP URL's user:password as ***
};

class CameraSource {
 public:
  // Checks the options (std::invalid_argument naming the accepted forms and what came); opens
  // nothing yet.
  explicit CameraSource(CameraOptions options);
  ~CameraSource();  // stop()
  CameraSource(const CameraSource&) = delete;
  CameraSource& operator=(const CameraSource&) = delete;

  // Starts the capture thread (no-op when started and not stopped: after kFailed, stop() then
  // start() tries again). Returns at once; the source opens in the thread.
  void start();
  // Interrupts the source and joins the thread; returns within about 100 ms of FFmpeg's polling
  // plus one frame's decode/encode, even while the source blocks. The last frame stays in latest().
  void stop();

  // The newest frame, or nullptr before the first.
  std::shared_ptr<const CameraFrame> latest() const;
  // Waits until a frame with seq > after_seq is in the slot or the timeout passes; true if one is.
  bool wait_newer(std::uint64_t after_seq, std::chrono::milliseconds timeout) const;
  // Called from the capture thread right after each frame is published (latest() then returns
  // that frame). It must be cheap and never block — it delays capture — e.g. post to an
  // io_context or notify a condition variable. Set before start(); std::logic_error otherwise.
  void on_frame(std::function<void()> callback);

  CameraStats stats() const;
  const CameraOptions& options() const { return options_; }

 private:
  struct Capture;  // the FFmpeg state of one open source (camera_source.cpp)
  friend struct Capture;

  void run();
  // Waits up to `d` unless stop() is called; false if it was.
  bool wait_unless_stopped(std::chrono::steady_clock::duration d);
  void set_state(CameraState s);
  void set_error(std::string what);
  void publish(std::shared_ptr<CameraFrame> frame, bool passed_through);
  void count_captured();
  void count_skipped();
  void count_oversize();
  void count_failed(std::string what);

  const CameraOptions options_;
  std::function<void()> on_frame_;

  mutable std::mutex stop_mu_;
  std::condition_variable stop_cv_;
  std::atomic<bool> stop_requested_{false};  // read by FFmpeg's interrupt callback
  std::thread thread_;

  mutable std::mutex slot_mu_;
  mutable std::condition_variable slot_cv_;
  std::shared_ptr<const CameraFrame> latest_;
  std::uint64_t seq_ = 0;

  mutable std::mutex stats_mu_;
  CameraStats stats_;
  std::deque<std::chrono::steady_clock::time_point> recent_;  // publish times, last 2 s
};

}  // namespace telearm::camera
