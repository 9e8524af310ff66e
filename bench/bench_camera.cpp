// bench_camera.cpp — CPU per frame of camera capture (src/telearm/camera), paced as a real
// camera is (30 fps), so the figures are what `telearm run --camera` costs the station:
//   camera/passthrough_http_640x480   MJPEG over HTTP from an `ffmpeg -re ... -f mpjpeg -listen 1`
//                                     child; frames fit the bounds, so they are passed through
//   camera/encode_lavfi_yuyv_640x480  lavfi testsrc2 as YUYV (a webcam's raw format): decode,
//                                     convert to yuvj420p, JPEG-encode every frame
//   camera/lavfi_generate_yuyv_640x480  the lavfi graph alone, read flat out: the part of the line
//                                     above that a real camera does not cost
// Counters: frames_per_s (frames published per wall-clock second), cpu_ms_per_frame (this
// process's CPU, all threads, per published frame: the capture thread does the work, the
// benchmark thread sleeps in wait_newer). The ffmpeg child's own CPU is not counted.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <chrono>
#include <memory>

#include "ffmpeg_support.hpp"
#include "telearm/camera/camera_source.hpp"

namespace {

namespace cam = telearm::camera;
namespace ct = telearm::camera::testing;
using namespace std::chrono_literals;

double process_cpu_s() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_utime.tv_sec + ru.ru_stime.tv_sec + (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec) * 1e-6;
}

// Waits for one new frame per iteration; counters from the seq numbers, so a frame published
// while the benchmark thread was not looking is still counted.
void measure(benchmark::State& state, cam::CameraSource& cs, bool expect_passthrough) {
  if (!cs.wait_newer(0, 20000ms)) {
    state.SkipWithError(("no frame from " + cs.options().source + ": " + cs.stats().last_error).c_str());
    return;
  }
  const std::uint64_t seq0 = cs.latest()->seq;
  std::uint64_t seq = seq0;
  const double cpu0 = process_cpu_s();
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    if (!cs.wait_newer(seq, 5000ms)) {
      state.SkipWithError(("frames stopped: " + cs.stats().last_error).c_str());
      return;
    }
    seq = cs.latest()->seq;
  }
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double frames = static_cast<double>(seq - seq0);
  state.counters["frames_per_s"] = frames / wall_s;
  state.counters["cpu_ms_per_frame"] = (process_cpu_s() - cpu0) * 1e3 / frames;
  const auto s = cs.stats();
  if (expect_passthrough != (s.frames_encoded == 0)) state.SkipWithError("frames took the other path than measured");
}

void BM_PassthroughHttp(benchmark::State& state) {
  const int port = ct::free_loopback_port();
  ct::FfmpegMjpegServer server(port, "testsrc2=size=640x480:rate=30");
  if (!server.wait_listening(20s)) {
    state.SkipWithError("ffmpeg did not start listening (is it installed?)");
    return;
  }
  cam::CameraOptions opt;
  opt.source = server.url();
  opt.max_fps = 60;  // above the source: every frame is taken
  cam::CameraSource cs(opt);
  cs.start();
  measure(state, cs, true);
}

void BM_EncodeLavfiYuyv(benchmark::State& state) {
  cam::CameraOptions opt;
  opt.source = "lavfi:testsrc2=size=640x480:rate=30,format=yuyv422";
  opt.max_fps = 60;
  cam::CameraSource cs(opt);
  cs.start();
  measure(state, cs, false);
}

void BM_LavfiGenerate(benchmark::State& state) {
  avdevice_register_all();
  AVFormatContext* fmt = nullptr;
  if (avformat_open_input(&fmt, "testsrc2=size=640x480:rate=30,format=yuyv422", av_find_input_format("lavfi"),
                          nullptr) < 0) {
    state.SkipWithError("cannot open the lavfi graph");
    return;
  }
  AVPacket* pkt = av_packet_alloc();
  const double cpu0 = process_cpu_s();
  std::int64_t frames = 0;
  for (auto _ : state) {
    if (av_read_frame(fmt, pkt) < 0) {
      state.SkipWithError("lavfi ended");
      break;
    }
    av_packet_unref(pkt);
    ++frames;
  }
  if (frames > 0) state.counters["cpu_ms_per_frame"] = (process_cpu_s() - cpu0) * 1e3 / static_cast<double>(frames);
  av_packet_free(&pkt);
  avformat_close_input(&fmt);
}

}  // namespace

BENCHMARK(BM_PassthroughHttp)->Name("camera/passthrough_http_640x480")->Iterations(90)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_EncodeLavfiYuyv)->Name("camera/encode_lavfi_yuyv_640x480")->Iterations(90)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_LavfiGenerate)->Name("camera/lavfi_generate_yuyv_640x480")->Iterations(300)->Unit(benchmark::kMillisecond);
