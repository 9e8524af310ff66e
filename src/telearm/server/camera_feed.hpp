// camera_feed.hpp — what the server relays on /camera (docs/api.md "Camera"): the newest JPEG
// frame of a camera, behind an interface so the server needs no capture library (telearm run
// adapts camera::CameraSource to it, src/telearm/camera). Thread-safe: latest() and status() are
// called from the server's I/O threads; the feed calls WebServer::camera_frame_ready() from its
// capture thread after each new frame.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>

namespace telearm::server {

struct CameraFeedFrame {
  std::uint64_t seq = 0;                           ///< increases with every frame
  std::int64_t capture_unix_us = 0;                ///< wall clock at capture (for the page's display)
  std::chrono::steady_clock::time_point captured;  ///< steady clock at capture (the frame's age)
  int width = 0, height = 0;
  std::shared_ptr<const std::string> jpeg;         ///< one complete JPEG image
};

struct CameraFeedStatus {
  std::string state;   ///< "connecting", "streaming", "reconnecting", "failed", "stopped"
  std::string error;   ///< the latest failure ("" if none)
  std::string source;  ///< safe to show (no password)
  double max_fps = 15;
  int max_width = 640, max_height = 480;
};

class CameraFeed {
 public:
  virtual ~CameraFeed() = default;
  /// The newest frame (seq 0: none yet).
  virtual CameraFeedFrame latest() = 0;
  virtual CameraFeedStatus status() = 0;
};

}  // namespace telearm::server
