// ffmpeg_support.hpp — helpers for the camera tests and benchmark: an `ffmpeg -f mpjpeg -listen 1`
// child serving a lavfi pattern as MJPEG over HTTP on loopback (what an IP camera or a
// mjpg-streamer does), a free loopback port, and independent decoding with libavcodec.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavdevice/avdevice.h>
#include <libavformat/avformat.h>
#include <libswscale/swscale.h>
}

#ifndef TELEARM_FFMPEG_EXE
#define TELEARM_FFMPEG_EXE "/usr/bin/ffmpeg"
#endif

namespace telearm::camera::testing {

// A loopback TCP port nobody listens on right now (bound to port 0, then released).
inline int free_loopback_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof a;
  if (fd < 0 || ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0)
    throw std::runtime_error("free_loopback_port: cannot bind a loopback socket");
  const int port = ntohs(a.sin_port);
  ::close(fd);
  return port;
}

// True when something listens on 127.0.0.1:port or has accepted a connection there (`ffmpeg
// -listen 1` closes its listening socket once its one client is in, and a client retrying every
// few ms can get in between two looks), read from /proc/net/tcp so that the check does not use up
// that single connection.
inline bool loopback_listening(int port) {
  std::ifstream in("/proc/net/tcp");
  std::string line;
  char want[32];
  std::snprintf(want, sizeof want, "0100007F:%04X", port);
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    char local[64], remote[64], state[8];
    if (std::sscanf(line.c_str(), "%*s %63s %63s %7s", local, remote, state) == 3 && want == std::string(local) &&
        (std::string(state) == "0A" || std::string(state) == "01"))
      return true;
  }
  return false;
}

// `ffmpeg -re -f lavfi -i GRAPH -f mpjpeg -listen 1 http://127.0.0.1:PORT/`: serves one client,
// paced to the pattern's frame rate. Killed (SIGKILL) and reaped by kill() or the destructor; dies
// with the test process too (PR_SET_PDEATHSIG).
class FfmpegMjpegServer {
 public:
  FfmpegMjpegServer(int port, const std::string& graph, int qscale = 5) : port_(port) {
    const std::string url = "http://127.0.0.1:" + std::to_string(port) + "/";
    const std::string q = std::to_string(qscale);
    std::vector<std::string> args = {TELEARM_FFMPEG_EXE, "-nostdin", "-hide_banner", "-loglevel", "error", "-re",
                                     "-f", "lavfi", "-i", graph, "-pix_fmt", "yuvj420p", "-q:v", q,
                                     "-f", "mpjpeg", "-listen", "1", url};
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid_ = ::fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      ::prctl(PR_SET_PDEATHSIG, SIGKILL);
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
  }
  ~FfmpegMjpegServer() { kill(); }
  FfmpegMjpegServer(const FfmpegMjpegServer&) = delete;
  FfmpegMjpegServer& operator=(const FfmpegMjpegServer&) = delete;

  // Waits until it listens (or already serves its client); false at the deadline or if it exited.
  bool wait_listening(std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < end) {
      if (loopback_listening(port_)) return true;
      int status = 0;
      if (pid_ > 0 && ::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return false;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return loopback_listening(port_);
  }
  void kill() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }
  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_) + "/"; }

 private:
  int port_;
  pid_t pid_ = -1;
};

// An RGB24 image, tightly packed.
struct RgbImage {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> rgb;
};

inline RgbImage to_rgb(const AVFrame* f, int width, int height) {
  SwsContext* sws = sws_getContext(f->width, f->height, static_cast<AVPixelFormat>(f->format), width, height,
                                   AV_PIX_FMT_RGB24, SWS_BILINEAR, nullptr, nullptr, nullptr);
  if (!sws) throw std::runtime_error("to_rgb: no swscale context");
  RgbImage img{width, height, std::vector<std::uint8_t>(static_cast<std::size_t>(width) * height * 3)};
  std::uint8_t* dst[4] = {img.rgb.data(), nullptr, nullptr, nullptr};
  int dst_stride[4] = {width * 3, 0, 0, 0};
  sws_scale(sws, f->data, f->linesize, 0, f->height, dst, dst_stride);
  sws_freeContext(sws);
  return img;
}

// Decodes one JPEG with libavcodec's mjpeg decoder (independent of the capture code).
inline RgbImage decode_jpeg(const std::string& jpeg) {
  const AVCodec* codec = avcodec_find_decoder(AV_CODEC_ID_MJPEG);
  AVCodecContext* ctx = avcodec_alloc_context3(codec);
  if (avcodec_open2(ctx, codec, nullptr) < 0) throw std::runtime_error("decode_jpeg: cannot open decoder");
  AVPacket* pkt = av_packet_alloc();
  av_new_packet(pkt, static_cast<int>(jpeg.size()));
  std::copy(jpeg.begin(), jpeg.end(), pkt->data);
  AVFrame* f = av_frame_alloc();
  RgbImage img;
  int r = avcodec_send_packet(ctx, pkt);
  if (r >= 0) r = avcodec_send_packet(ctx, nullptr);  // flush: the one frame comes out now
  if (avcodec_receive_frame(ctx, f) >= 0) img = to_rgb(f, f->width, f->height);
  av_frame_free(&f);
  av_packet_free(&pkt);
  avcodec_free_context(&ctx);
  if (img.width == 0) throw std::runtime_error("decode_jpeg: not a decodable JPEG");
  return img;
}

// The first frame of a lavfi graph, decoded straight from libavdevice and scaled to width x height.
inline RgbImage lavfi_first_frame(const std::string& graph, int width, int height) {
  avdevice_register_all();
  AVFormatContext* fmt = nullptr;
  if (avformat_open_input(&fmt, graph.c_str(), av_find_input_format("lavfi"), nullptr) < 0)
    throw std::runtime_error("lavfi_first_frame: cannot open " + graph);
  const AVCodecParameters* par = fmt->streams[0]->codecpar;
  const AVCodec* codec = avcodec_find_decoder(par->codec_id);
  AVCodecContext* ctx = avcodec_alloc_context3(codec);
  avcodec_parameters_to_context(ctx, par);
  avcodec_open2(ctx, codec, nullptr);
  AVPacket* pkt = av_packet_alloc();
  AVFrame* f = av_frame_alloc();
  RgbImage img;
  while (img.width == 0 && av_read_frame(fmt, pkt) >= 0) {
    if (avcodec_send_packet(ctx, pkt) >= 0 && avcodec_receive_frame(ctx, f) >= 0) img = to_rgb(f, width, height);
    av_packet_unref(pkt);
  }
  av_frame_free(&f);
  av_packet_free(&pkt);
  avcodec_free_context(&ctx);
  avformat_close_input(&fmt);
  if (img.width == 0) throw std::runtime_error("lavfi_first_frame: no frame from " + graph);
  return img;
}

// `img` as one JPEG from libavcodec's mjpeg encoder (yuvj420p) at `qscale` (2 best .. 31);
// `standard_huffman` uses the JPEG standard's tables (what a DHT-less MJPEG frame assumes)
// instead of tables optimised for the image.
inline std::string encode_jpeg(const RgbImage& img, int qscale, bool standard_huffman) {
  const AVCodec* codec = avcodec_find_encoder(AV_CODEC_ID_MJPEG);
  AVCodecContext* ctx = avcodec_alloc_context3(codec);
  ctx->width = img.width;
  ctx->height = img.height;
  ctx->pix_fmt = AV_PIX_FMT_YUVJ420P;
  ctx->time_base = AVRational{1, 30};
  ctx->flags |= AV_CODEC_FLAG_QSCALE;
  ctx->global_quality = FF_QP2LAMBDA * qscale;
  AVDictionary* opts = nullptr;
  if (standard_huffman) av_dict_set(&opts, "huffman", "default", 0);
  const int opened = avcodec_open2(ctx, codec, &opts);
  av_dict_free(&opts);
  if (opened < 0) throw std::runtime_error("encode_jpeg: cannot open the mjpeg encoder");
  AVFrame* f = av_frame_alloc();
  f->format = AV_PIX_FMT_YUVJ420P;
  f->width = img.width;
  f->height = img.height;
  av_frame_get_buffer(f, 0);
  SwsContext* sws = sws_getContext(img.width, img.height, AV_PIX_FMT_RGB24, img.width, img.height,
                                   AV_PIX_FMT_YUVJ420P, SWS_BILINEAR, nullptr, nullptr, nullptr);
  const std::uint8_t* src[4] = {img.rgb.data(), nullptr, nullptr, nullptr};
  const int src_stride[4] = {img.width * 3, 0, 0, 0};
  sws_scale(sws, src, src_stride, 0, img.height, f->data, f->linesize);
  sws_freeContext(sws);
  f->quality = ctx->global_quality;
  f->pts = 0;
  AVPacket* pkt = av_packet_alloc();
  std::string jpeg;
  if (avcodec_send_frame(ctx, f) >= 0 && avcodec_receive_packet(ctx, pkt) >= 0)
    jpeg.assign(reinterpret_cast<const char*>(pkt->data), static_cast<std::size_t>(pkt->size));
  av_packet_free(&pkt);
  av_frame_free(&f);
  avcodec_free_context(&ctx);
  if (jpeg.empty()) throw std::runtime_error("encode_jpeg: the encoder gave nothing");
  return jpeg;
}

// The JPEG without its DHT segments, as many webcams send MJPEG (the decoder assumes the
// standard tables).
inline std::string strip_huffman_tables(const std::string& jpeg) {
  std::string out = jpeg.substr(0, 2);
  std::size_t i = 2;
  while (i + 4 <= jpeg.size()) {
    const auto m = static_cast<std::uint8_t>(jpeg[i + 1]);
    if (m == 0xDA) break;  // SOS: the rest is scan data
    const std::size_t len = (std::size_t{static_cast<std::uint8_t>(jpeg[i + 2])} << 8) | static_cast<std::uint8_t>(jpeg[i + 3]);
    if (m != 0xC4) out += jpeg.substr(i, 2 + len);
    i += 2 + len;
  }
  return out + jpeg.substr(i);
}

// Largest difference (0..255) between the mean colours of corresponding 16x16 blocks.
inline double max_block_mean_diff(const RgbImage& a, const RgbImage& b) {
  if (a.width != b.width || a.height != b.height) throw std::runtime_error("max_block_mean_diff: sizes differ");
  double worst = 0;
  constexpr int kBlock = 16;
  for (int by = 0; by + kBlock <= a.height; by += kBlock) {
    for (int bx = 0; bx + kBlock <= a.width; bx += kBlock) {
      for (int c = 0; c < 3; ++c) {
        double sa = 0, sb = 0;
        for (int y = by; y < by + kBlock; ++y) {
          for (int x = bx; x < bx + kBlock; ++x) {
            const std::size_t i = (static_cast<std::size_t>(y) * a.width + x) * 3 + c;
            sa += a.rgb[i];
            sb += b.rgb[i];
          }
        }
        worst = std::max(worst, std::abs(sa - sb) / (kBlock * kBlock));
      }
    }
  }
  return worst;
}

}  // namespace telearm::camera::testing
