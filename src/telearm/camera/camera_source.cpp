// camera_source.cpp — the capture thread: open with back-off, read, pass through or
// decode/scale/encode, publish (camera_source.hpp; docs/camera.md).
#include "telearm/camera/camera_source.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstring>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <utility>

#include "telearm/errors.hpp"

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavdevice/avdevice.h>
#include <libavformat/avformat.h>
#include <libavutil/imgutils.h>
#include <libavutil/log.h>
#include <libswscale/swscale.h>
}

namespace telearm::camera {

namespace {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

enum class Kind { kV4l2, kHttp, kLavfi };

struct ParsedSource {
  Kind kind;
  std::string url;  // what avformat_open_input gets: the device path, the URL, the graph
  std::string shown;  // the source for messages (stats().last_error reaches browser pages):
                      // an HTTP URL's user:password replaced by ***
};

std::string without_credentials(const std::string& url) {
  const auto host_at = url.find("://") + 3;
  const auto path_at = url.find_first_of("/?#", host_at);
  const auto at = url.rfind('@', path_at == std::string::npos ? url.size() : path_at);
  if (at == std::string::npos || at < host_at) return url;
  return url.substr(0, host_at) + "***" + url.substr(at);
}

constexpr const char* kAcceptedForms =
    "expected /dev/videoN (or /dev/v4l/by-id/... / by-path/...), http://HOST/... or "
    "https://HOST/... (MJPEG over HTTP), or lavfi:GRAPH (e.g. lavfi:testsrc2=size=640x480:rate=30)";

bool starts_with(const std::string& s, const char* prefix) { return s.rfind(prefix, 0) == 0; }

ParsedSource parse_source(const std::string& s) {
  if (starts_with(s, "/dev/video")) {
    const std::string n = s.substr(std::strlen("/dev/video"));
    if (!n.empty() && std::all_of(n.begin(), n.end(), [](char c) { return c >= '0' && c <= '9'; }))
      return {Kind::kV4l2, s, s};
  } else if (starts_with(s, "/dev/v4l/by-id/") || starts_with(s, "/dev/v4l/by-path/")) {
    if (s.back() != '/') return {Kind::kV4l2, s, s};
  } else if (starts_with(s, "http://") || starts_with(s, "https://")) {
    const auto host_at = s.find("://") + 3;
    if (s.size() > host_at && s[host_at] != '/') return {Kind::kHttp, s, without_credentials(s)};
  } else if (starts_with(s, "lavfi:")) {
    if (s.size() > std::strlen("lavfi:")) return {Kind::kLavfi, s.substr(std::strlen("lavfi:")), s};
  }
  fail("camera source", fmt::format("{}; got '{}'", kAcceptedForms, s));
}

void check_options(const CameraOptions& o) {
  parse_source(o.source);
  if (o.max_width < 16 || o.max_width > 8192 || o.max_height < 16 || o.max_height > 8192)
    fail("camera options", fmt::format("max_width and max_height must be 16..8192 pixels; got {} x {}",
                                       o.max_width, o.max_height));
  if (!(o.max_fps > 0 && o.max_fps <= 1000))
    fail("camera options", fmt::format("max_fps must be > 0 and <= 1000; got {}", o.max_fps));
  if (o.jpeg_quality < 1 || o.jpeg_quality > 100)
    fail("camera options", fmt::format("jpeg_quality must be 1..100; got {}", o.jpeg_quality));
  if (o.max_frame_bytes < 1024)
    fail("camera options", fmt::format("max_frame_bytes must be at least 1024; got {}", o.max_frame_bytes));
  if (o.reconnect_initial.count() < 1 || o.reconnect_max < o.reconnect_initial)
    fail("camera options", fmt::format("reconnect back-off must be 1 ms <= initial <= max; got {} ms .. {} ms",
                                       o.reconnect_initial.count(), o.reconnect_max.count()));
  if (o.stall_timeout.count() < 100)
    fail("camera options", fmt::format("stall_timeout must be at least 100 ms; got {} ms", o.stall_timeout.count()));
}

std::string av_error(int err) {
  char buf[AV_ERROR_MAX_STRING_SIZE] = {};
  av_strerror(err, buf, sizeof buf);
  return buf;
}

// FFmpeg explains a failure (e.g. "No such filter: 'x'") only in its log; the capture thread
// collects the error lines logged while it works so that last_error can carry them. Everything is
// still forwarded to FFmpeg's default logger at its level, lowered to AV_LOG_FATAL unless the
// program had chosen another (the reconnect loop would otherwise print each refused connection).
thread_local bool t_collect_log = false;
thread_local std::string t_log_errors;

void log_callback(void* avcl, int level, const char* format, va_list args) {
  if (t_collect_log && level <= AV_LOG_ERROR) {
    char line[512];
    int print_prefix = 0;
    va_list copy;
    va_copy(copy, args);
    av_log_format_line2(avcl, level, format, copy, line, sizeof line, &print_prefix);
    va_end(copy);
    std::string text(line);
    while (!text.empty() && (text.back() == '\n' || text.back() == '\r')) text.pop_back();
    if (!text.empty() && t_log_errors.size() < 400) t_log_errors += (t_log_errors.empty() ? "" : "; ") + text;
  }
  if (level <= av_log_get_level()) av_log_default_callback(avcl, level, format, args);
}

void init_ffmpeg_once() {
  static std::once_flag once;
  std::call_once(once, [] {
    avdevice_register_all();
    avformat_network_init();
    if (av_log_get_level() == AV_LOG_INFO) av_log_set_level(AV_LOG_FATAL);
    av_log_set_callback(log_callback);
  });
}

// What a JPEG's headers say, read up to its first SOS without decoding anything.
struct JpegInfo {
  int width = 0;
  int height = 0;
  bool browser_codable = false;  // baseline, extended or progressive Huffman (not arithmetic, lossless)
  bool has_dht = false;          // many webcams omit the Huffman tables (MJPEG's default tables)
};

std::optional<JpegInfo> read_jpeg_header(const std::uint8_t* p, std::size_t n) {
  if (n < 4 || p[0] != 0xFF || p[1] != 0xD8) return std::nullopt;
  JpegInfo info;
  bool sof = false;
  std::size_t i = 2;
  while (i + 4 <= n) {
    if (p[i] != 0xFF) return std::nullopt;
    const std::uint8_t m = p[i + 1];
    if (m == 0xFF) {  // fill byte
      ++i;
      continue;
    }
    if (m == 0x01 || (m >= 0xD0 && m <= 0xD7)) {  // no length field
      i += 2;
      continue;
    }
    const std::size_t len = (std::size_t{p[i + 2]} << 8) | p[i + 3];
    if (len < 2 || i + 2 + len > n) return std::nullopt;
    if (m == 0xDA) return sof ? std::optional<JpegInfo>(info) : std::nullopt;  // SOS: headers done
    if (m == 0xC4) info.has_dht = true;
    if (m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC) {
      if (len < 8) return std::nullopt;
      info.height = (p[i + 5] << 8) | p[i + 6];
      info.width = (p[i + 7] << 8) | p[i + 8];
      info.browser_codable = m == 0xC0 || m == 0xC1 || m == 0xC2;
      sof = true;
    }
    i += 2 + len;
  }
  return std::nullopt;
}

// Fit w x h inside max_w x max_h, aspect kept, never enlarged.
std::pair<int, int> fit_inside(int w, int h, int max_w, int max_h) {
  if (w <= max_w && h <= max_h) return {w, h};
  const double s = std::min(static_cast<double>(max_w) / w, static_cast<double>(max_h) / h);
  return {std::clamp(static_cast<int>(std::lround(w * s)), 1, max_w),
          std::clamp(static_cast<int>(std::lround(h * s)), 1, max_h)};
}

// libjpeg-style quality 1..100 to the mjpeg encoder's qscale 31 (worst) .. 2 (best).
int qscale_for(int jpeg_quality) { return static_cast<int>(std::lround(2 + (100 - jpeg_quality) * 29.0 / 99.0)); }

// A failure of one open source: the text for last_error, and whether reopening could help.
struct SourceFailure {
  std::string what;
  bool permanent = false;
};

}  // namespace

const char* to_string(CameraState s) {
  switch (s) {
    case CameraState::kStopped: return "stopped";
    case CameraState::kConnecting: return "connecting";
    case CameraState::kStreaming: return "streaming";
    case CameraState::kReconnecting: return "reconnecting";
    case CameraState::kFailed: return "failed";
  }
  return "unknown";
}

// The FFmpeg state of one open source; freed when the source fails or the thread stops.
struct CameraSource::Capture {
  CameraSource& owner;
  const CameraOptions& opt;
  ParsedSource src;

  AVFormatContext* fmt_ctx = nullptr;
  int stream_index = -1;
  AVRational time_base{1, 1};
  bool intra_only = true;
  AVCodecContext* dec = nullptr;
  AVCodecContext* enc = nullptr;
  SwsContext* sws = nullptr;
  AVPacket* pkt = av_packet_alloc();
  AVPacket* out = av_packet_alloc();
  AVFrame* decoded = av_frame_alloc();
  AVFrame* scaled = av_frame_alloc();
  std::int64_t enc_pts = 0;

  // Progress deadline for the interrupt callback; `stalled` tells a deadline from a stop.
  std::atomic<std::int64_t> deadline_ns{0};
  std::atomic<bool> stalled{false};

  // Rate limit: the earliest time the next frame is due.
  std::optional<Clock::time_point> next_due;
  // lavfi pacing: a generated graph has no clock, so frames are released at their timestamps.
  std::optional<Clock::time_point> pace_t0;
  std::int64_t pace_pts0_us = 0;

  Capture(CameraSource& o, ParsedSource s) : owner(o), opt(o.options_), src(std::move(s)) {}
  ~Capture() {
    avformat_close_input(&fmt_ctx);
    avcodec_free_context(&dec);
    avcodec_free_context(&enc);
    sws_freeContext(sws);
    av_packet_free(&pkt);
    av_packet_free(&out);
    av_frame_free(&decoded);
    av_frame_free(&scaled);
  }
  Capture(const Capture&) = delete;
  Capture& operator=(const Capture&) = delete;

  static int interrupt(void* opaque) {
    auto* c = static_cast<Capture*>(opaque);
    if (c->owner.stop_requested_.load(std::memory_order_relaxed)) return 1;
    if (Clock::now().time_since_epoch().count() > c->deadline_ns.load(std::memory_order_relaxed)) {
      c->stalled = true;
      return 1;
    }
    return 0;
  }
  // Before each open and after each packet read: a new progress deadline, and FFmpeg's log lines
  // of what went well so far forgotten (a failure's message carries only its own).
  void arm_deadline() {
    deadline_ns = (Clock::now() + opt.stall_timeout).time_since_epoch().count();
    stalled = false;
    t_log_errors.clear();
  }
  bool past_deadline() const { return Clock::now().time_since_epoch().count() > deadline_ns.load(); }

  std::string failure_text(const std::string& step, int err) {
    std::string text = stalled ? fmt::format("{}: no data from {} for {} ms (stalled)", step, src.shown,
                                             opt.stall_timeout.count())
                               : fmt::format("{} {}: {}", step, src.shown, av_error(err));
    if (!t_log_errors.empty()) text += " (" + t_log_errors + ")";
    t_log_errors.clear();
    if (src.kind == Kind::kHttp && src.url != src.shown) {  // in case FFmpeg's own text quoted the URL with its password
      const auto host_at = src.url.find("://") + 3;
      const std::string userinfo = src.url.substr(host_at, src.url.find('@', host_at) - host_at);
      for (auto at = text.find(userinfo); at != std::string::npos; at = text.find(userinfo, at + 3))
        text.replace(at, userinfo.size(), "***");
    }
    return text;
  }

  // avformat_open_input with the source's options; for V4L2 first asking for MJPEG.
  int open_input(bool ask_mjpeg) {
    const char* format_name = src.kind == Kind::kV4l2 ? "video4linux2" : src.kind == Kind::kHttp ? "mpjpeg" : "lavfi";
    const AVInputFormat* ifmt = av_find_input_format(format_name);
    if (!ifmt) return AVERROR_DEMUXER_NOT_FOUND;
    AVDictionary* dict = nullptr;
    if (src.kind == Kind::kV4l2) {
      if (ask_mjpeg) av_dict_set(&dict, "input_format", "mjpeg", 0);
      av_dict_set(&dict, "video_size", fmt::format("{}x{}", opt.max_width, opt.max_height).c_str(), 0);
      av_dict_set(&dict, "framerate", fmt::format("{}", opt.max_fps).c_str(), 0);
    } else if (src.kind == Kind::kHttp) {
      av_dict_set(&dict, "user_agent", "telearm-camera", 0);
    }
    fmt_ctx = avformat_alloc_context();
    fmt_ctx->interrupt_callback = {&Capture::interrupt, this};
    // V4L2 blocks in an ioctl that never looks at the interrupt callback; non-blocking reads
    // return EAGAIN instead and the loop below waits in short, stoppable steps.
    if (src.kind == Kind::kV4l2) fmt_ctx->flags |= AVFMT_FLAG_NONBLOCK;
    arm_deadline();
    const int r = avformat_open_input(&fmt_ctx, src.url.c_str(), ifmt, &dict);  // frees fmt_ctx on failure
    av_dict_free(&dict);
    return r;
  }

  std::optional<SourceFailure> open() {
    int r = open_input(true);
    // A device without an MJPEG mode refuses the format: open it again in its own (YUYV mostly).
    // A missing, busy or forbidden device would only say so twice.
    if (r < 0 && src.kind == Kind::kV4l2 && !owner.stop_requested_ && r != AVERROR(ENOENT) &&
        r != AVERROR(EACCES) && r != AVERROR(EBUSY) && !stalled) {
      t_log_errors.clear();
      r = open_input(false);
    }
    if (r == AVERROR(EACCES) && src.kind == Kind::kV4l2)
      t_log_errors += (t_log_errors.empty() ? "" : "; ") + std::string("the station's user needs read/write access to the device, e.g. the video group");
    if (r == AVERROR_DEMUXER_NOT_FOUND)
      return SourceFailure{fmt::format("this FFmpeg has no input format for {} (libavdevice without v4l2/lavfi?)",
                                       src.shown), true};
    if (r < 0) return SourceFailure{failure_text("open", r), src.kind == Kind::kLavfi};
    stream_index = av_find_best_stream(fmt_ctx, AVMEDIA_TYPE_VIDEO, -1, -1, nullptr, 0);
    if (stream_index < 0) return SourceFailure{fmt::format("open {}: no video stream", src.shown), src.kind == Kind::kLavfi};
    const AVStream* st = fmt_ctx->streams[stream_index];
    time_base = st->time_base;
    const AVCodecDescriptor* d = avcodec_descriptor_get(st->codecpar->codec_id);
    intra_only = d && (d->props & AV_CODEC_PROP_INTRA_ONLY);
    return std::nullopt;
  }

  std::optional<SourceFailure> open_decoder() {
    const AVCodecParameters* par = fmt_ctx->streams[stream_index]->codecpar;
    const AVCodec* codec = avcodec_find_decoder(par->codec_id);
    if (!codec)
      return SourceFailure{fmt::format("{}: no decoder for its codec '{}'", src.shown, avcodec_get_name(par->codec_id)), true};
    dec = avcodec_alloc_context3(codec);
    int r = avcodec_parameters_to_context(dec, par);
    dec->thread_count = 1;  // the station's cores belong to its control loop first
    if (r >= 0) r = avcodec_open2(dec, codec, nullptr);
    if (r < 0) return SourceFailure{failure_text("open decoder for", r), true};
    return std::nullopt;
  }

  bool rate_ok(Clock::time_point now) {
    const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / opt.max_fps));
    // A frame up to a tenth of a period early still counts: a 30 fps camera limited to 5 fps then
    // gives every 6th frame, not every 7th when the clock jitters.
    if (next_due && now + period / 10 < *next_due) return false;
    next_due = (next_due && now - *next_due < period) ? *next_due + period : now + period;
    return true;
  }

  // Sleeps until a lavfi frame's timestamp comes due (as ffmpeg -re does); false if stopped.
  bool pace(const AVPacket* p) {
    if (src.kind != Kind::kLavfi || p->pts == AV_NOPTS_VALUE) return true;
    const std::int64_t t_us = av_rescale_q(p->pts, time_base, AVRational{1, 1000000});
    const auto now = Clock::now();
    if (!pace_t0 || t_us < pace_pts0_us) {
      pace_t0 = now;
      pace_pts0_us = t_us;
      return true;
    }
    const auto due = *pace_t0 + std::chrono::microseconds(t_us - pace_pts0_us);
    if (now - due > 1s) {  // the machine fell behind: start again from here rather than burst
      pace_t0 = now;
      pace_pts0_us = t_us;
      return true;
    }
    return due <= now || owner.wait_unless_stopped(due - now);
  }

  std::optional<SourceFailure> ensure_encoder(int w, int h) {
    if (enc && enc->width == w && enc->height == h) return std::nullopt;
    avcodec_free_context(&enc);
    const AVCodec* codec = avcodec_find_encoder(AV_CODEC_ID_MJPEG);
    if (!codec) return SourceFailure{"this FFmpeg has no mjpeg encoder", true};
    enc = avcodec_alloc_context3(codec);
    enc->width = w;
    enc->height = h;
    enc->pix_fmt = AV_PIX_FMT_YUVJ420P;
    enc->time_base = AVRational{1, 1000};
    enc->flags |= AV_CODEC_FLAG_QSCALE;
    enc->global_quality = FF_QP2LAMBDA * qscale_for(opt.jpeg_quality);
    enc->thread_count = 1;
    const int r = avcodec_open2(enc, codec, nullptr);
    if (r < 0) return SourceFailure{failure_text("open mjpeg encoder for", r), true};
    av_frame_unref(scaled);
    scaled->format = AV_PIX_FMT_YUVJ420P;
    scaled->width = w;
    scaled->height = h;
    if (av_frame_get_buffer(scaled, 0) < 0) return SourceFailure{"out of memory for the scaled frame", true};
    return std::nullopt;
  }

  // Scales `decoded` into the bounds and encodes it; publishes unless it is still too large.
  std::optional<SourceFailure> encode_and_publish(Clock::time_point captured, std::int64_t unix_us) {
    const auto [w, h] = fit_inside(decoded->width, decoded->height, opt.max_width, opt.max_height);
    if (auto f = ensure_encoder(w, h)) return f;
    sws = sws_getCachedContext(sws, decoded->width, decoded->height, static_cast<AVPixelFormat>(decoded->format),
                               w, h, AV_PIX_FMT_YUVJ420P, SWS_BILINEAR, nullptr, nullptr, nullptr);
    if (!sws || av_frame_make_writable(scaled) < 0) {
      owner.count_failed(fmt::format("cannot convert {}x{} {} to {}x{} yuvj420p", decoded->width, decoded->height,
                                     av_get_pix_fmt_name(static_cast<AVPixelFormat>(decoded->format)), w, h));
      return std::nullopt;
    }
    sws_scale(sws, decoded->data, decoded->linesize, 0, decoded->height, scaled->data, scaled->linesize);
    scaled->pts = enc_pts++;
    scaled->quality = enc->global_quality;
    int r = avcodec_send_frame(enc, scaled);
    if (r >= 0) r = avcodec_receive_packet(enc, out);
    if (r < 0) {
      owner.count_failed(failure_text("encode a frame of", r));
      return std::nullopt;
    }
    if (static_cast<std::size_t>(out->size) > opt.max_frame_bytes) {
      owner.count_oversize();
    } else {
      auto frame = std::make_shared<CameraFrame>();
      frame->captured = captured;
      frame->capture_unix_us = unix_us;
      frame->width = w;
      frame->height = h;
      frame->jpeg.assign(reinterpret_cast<const char*>(out->data), static_cast<std::size_t>(out->size));
      owner.publish(std::move(frame), false);
    }
    av_packet_unref(out);
    return std::nullopt;
  }

  // One packet of the video stream: skip, pass through, or decode and encode.
  std::optional<SourceFailure> handle_packet() {
    if (!pace(pkt)) return std::nullopt;  // stopped while pacing: not counted at all
    owner.count_captured();
    const auto captured = Clock::now();
    const std::int64_t unix_us =
        std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
    if (intra_only && !rate_ok(captured)) {
      owner.count_skipped();
      return std::nullopt;
    }
    if (fmt_ctx->streams[stream_index]->codecpar->codec_id == AV_CODEC_ID_MJPEG &&
        static_cast<std::size_t>(pkt->size) <= opt.max_frame_bytes) {
      const auto info = read_jpeg_header(pkt->data, static_cast<std::size_t>(pkt->size));
      if (info && info->browser_codable && info->has_dht && info->width <= opt.max_width &&
          info->height <= opt.max_height) {
        auto frame = std::make_shared<CameraFrame>();
        frame->captured = captured;
        frame->capture_unix_us = unix_us;
        frame->width = info->width;
        frame->height = info->height;
        frame->jpeg.assign(reinterpret_cast<const char*>(pkt->data), static_cast<std::size_t>(pkt->size));
        owner.publish(std::move(frame), true);
        return std::nullopt;
      }
    }
    if (!dec) {
      if (auto f = open_decoder()) return f;
    }
    int r = avcodec_send_packet(dec, pkt);
    if (r < 0) {
      owner.count_failed(failure_text("decode a frame of", r));
      return std::nullopt;
    }
    while ((r = avcodec_receive_frame(dec, decoded)) >= 0) {
      std::optional<SourceFailure> f;
      if (intra_only || rate_ok(Clock::now())) {
        f = encode_and_publish(captured, unix_us);
      } else {
        owner.count_skipped();
      }
      av_frame_unref(decoded);
      if (f) return f;
    }
    if (r != AVERROR(EAGAIN) && r != AVERROR_EOF) owner.count_failed(failure_text("decode a frame of", r));
    return std::nullopt;
  }

  // Reads until the source fails (returned) or stop() (nullopt). `got_frame` says whether any
  // video packet came, which resets the back-off.
  std::optional<SourceFailure> stream(bool& got_frame) {
    if (auto f = open()) return f;
    arm_deadline();
    while (!owner.stop_requested_) {
      const int r = av_read_frame(fmt_ctx, pkt);
      if (r == AVERROR(EAGAIN)) {  // V4L2 in non-blocking mode: no frame yet
        if (past_deadline()) {
          stalled = true;
          return SourceFailure{failure_text("read", r)};
        }
        owner.wait_unless_stopped(10ms);
        continue;
      }
      if (r < 0) {
        if (owner.stop_requested_) return std::nullopt;
        return SourceFailure{failure_text("read", r)};
      }
      arm_deadline();
      std::optional<SourceFailure> f;
      if (pkt->stream_index == stream_index) {
        if (!got_frame) owner.set_state(CameraState::kStreaming);
        got_frame = true;
        f = handle_packet();
      }
      av_packet_unref(pkt);
      if (f) return f;
    }
    return std::nullopt;
  }
};

CameraSource::CameraSource(CameraOptions options) : options_(std::move(options)) {
  check_options(options_);
  stats_.source = parse_source(options_.source).shown;
}

CameraSource::~CameraSource() { stop(); }

void CameraSource::start() {
  if (thread_.joinable()) return;
  stop_requested_ = false;
  set_state(CameraState::kConnecting);
  thread_ = std::thread([this] { run(); });
}

void CameraSource::stop() {
  {
    std::lock_guard lk(stop_mu_);
    stop_requested_ = true;
  }
  stop_cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void CameraSource::on_frame(std::function<void()> callback) {
  if (thread_.joinable()) throw std::logic_error("CameraSource::on_frame: set the callback before start()");
  on_frame_ = std::move(callback);
}

bool CameraSource::wait_unless_stopped(Clock::duration d) {
  std::unique_lock lk(stop_mu_);
  return !stop_cv_.wait_for(lk, d, [this] { return stop_requested_.load(); });
}

void CameraSource::run() {
  init_ffmpeg_once();
  t_collect_log = true;
  const ParsedSource src = parse_source(options_.source);
  auto backoff = options_.reconnect_initial;
  while (!stop_requested_) {
    bool got_frame = false;
    std::optional<SourceFailure> failure;
    {
      Capture capture(*this, src);
      try {
        failure = capture.stream(got_frame);
      } catch (const std::exception& e) {  // bad_alloc and the like: treated as a source failure
        failure = SourceFailure{fmt::format("capture from {}: {}", src.shown, e.what())};
      }
    }
    if (!failure || stop_requested_) break;
    set_error(failure->what);
    if (failure->permanent) {
      set_state(CameraState::kFailed);
      return;
    }
    if (got_frame) backoff = options_.reconnect_initial;
    set_state(CameraState::kReconnecting);
    if (!wait_unless_stopped(backoff)) break;
    backoff = std::min(backoff * 2, options_.reconnect_max);
    std::lock_guard lk(stats_mu_);
    ++stats_.reconnects;
  }
  set_state(CameraState::kStopped);
}

void CameraSource::set_state(CameraState s) {
  std::lock_guard lk(stats_mu_);
  stats_.state = s;
}

void CameraSource::set_error(std::string what) {
  std::lock_guard lk(stats_mu_);
  stats_.last_error = std::move(what);
}

void CameraSource::count_captured() {
  std::lock_guard lk(stats_mu_);
  ++stats_.frames_captured;
}

void CameraSource::count_skipped() {
  std::lock_guard lk(stats_mu_);
  ++stats_.frames_skipped_rate;
}

void CameraSource::count_oversize() {
  std::lock_guard lk(stats_mu_);
  ++stats_.frames_dropped_oversize;
}

void CameraSource::count_failed(std::string what) {
  std::lock_guard lk(stats_mu_);
  ++stats_.frames_failed;
  stats_.last_error = std::move(what);
}

void CameraSource::publish(std::shared_ptr<CameraFrame> frame, bool passed_through) {
  const int w = frame->width;
  const int h = frame->height;
  const auto captured = frame->captured;
  {
    // The counters change under the slot's lock too, so whoever sees frame N in latest() also
    // sees it counted in stats() (lock order: slot, then stats).
    std::lock_guard lk(slot_mu_);
    frame->seq = ++seq_;
    {
      std::lock_guard sl(stats_mu_);
      ++(passed_through ? stats_.frames_passed_through : stats_.frames_encoded);
      stats_.last_seq = frame->seq;
      stats_.width = w;
      stats_.height = h;
      recent_.push_back(captured);
      while (!recent_.empty() && captured - recent_.front() > 2s) recent_.pop_front();
    }
    latest_ = std::move(frame);
  }
  slot_cv_.notify_all();
  if (on_frame_) on_frame_();
}

std::shared_ptr<const CameraFrame> CameraSource::latest() const {
  std::lock_guard lk(slot_mu_);
  return latest_;
}

bool CameraSource::wait_newer(std::uint64_t after_seq, std::chrono::milliseconds timeout) const {
  std::unique_lock lk(slot_mu_);
  return slot_cv_.wait_for(lk, timeout, [&] { return latest_ && latest_->seq > after_seq; });
}

CameraStats CameraSource::stats() const {
  std::lock_guard lk(stats_mu_);
  CameraStats s = stats_;
  const auto now = Clock::now();
  std::size_t n = 0;
  Clock::time_point first{};
  for (const auto& t : recent_) {
    if (now - t > 2s) continue;
    if (n++ == 0) first = t;
  }
  if (n >= 2 && recent_.back() > first)
    s.fps_measured = static_cast<double>(n - 1) / std::chrono::duration<double>(recent_.back() - first).count();
  return s;
}

}  // namespace telearm::camera
