// Protocol v1 codec benchmarks: encode and decode (parse byte by byte + typed decode) of the
// station's hot message, a 6-servo SET_TARGETS frame. The frame size is reported as a counter
// because it bounds the command rate a 115200 baud link can carry.
#include <benchmark/benchmark.h>

#include <cstdint>
#include <cstdlib>

#include "telearm/link/protocol/protocol.hpp"

namespace {

namespace proto = telearm::protocol;

proto::SetTargets sample_targets() {
  proto::SetTargets m;
  m.count = proto::kServoCount;
  const uint16_t pulses[proto::kServoCount] = {1389, 1944, 1167, 1722, 1278, 1056};
  for (uint8_t i = 0; i < proto::kServoCount; ++i) m.target_us[i] = pulses[i];
  return m;
}

void report_size(benchmark::State& state, size_t frame_bytes) {
  state.counters["frame_bytes"] = static_cast<double>(frame_bytes);
  // 10 bits per byte on an 8N1 line.
  state.counters["frames_per_s_at_115200"] = 115200.0 / (10.0 * static_cast<double>(frame_bytes));
  state.SetBytesProcessed(static_cast<int64_t>(state.iterations() * frame_bytes));
}

void encode_set_targets(benchmark::State& state) {
  proto::SetTargets m = sample_targets();
  uint8_t out[proto::kMaxFrameSize];
  uint8_t seq = 0;
  size_t n = 0;
  for (auto _ : state) {
    m.target_us[0] = static_cast<uint16_t>(1000 + seq);  // defeat constant folding
    n = proto::encode(m, seq++, out, sizeof out);
    benchmark::DoNotOptimize(out);
    benchmark::DoNotOptimize(n);
  }
  if (n == 0) state.SkipWithError("encode returned 0");
  report_size(state, n);
}

void decode_set_targets(benchmark::State& state) {
  uint8_t wire[proto::kMaxFrameSize];
  const size_t n = proto::encode(sample_targets(), 7, wire, sizeof wire);
  proto::FrameParser parser;
  proto::SetTargets m;
  size_t decoded = 0;
  for (auto _ : state) {
    for (size_t i = 0; i < n; ++i) {
      if (parser.feed(wire[i]) == proto::ParseStatus::kFrame &&
          proto::decode(parser.frame(), m) == proto::DecodeStatus::kOk) {
        ++decoded;
      }
    }
    benchmark::DoNotOptimize(m);
  }
  if (decoded != static_cast<size_t>(state.iterations())) state.SkipWithError("frame lost");
  report_size(state, n);
}

void roundtrip_set_targets(benchmark::State& state) {
  proto::SetTargets m = sample_targets();
  uint8_t wire[proto::kMaxFrameSize];
  proto::FrameParser parser;
  proto::SetTargets back;
  size_t n = 0;
  uint8_t seq = 0;
  for (auto _ : state) {
    m.target_us[5] = static_cast<uint16_t>(1000 + seq);
    n = proto::encode(m, seq++, wire, sizeof wire);
    for (size_t i = 0; i < n; ++i) {
      if (parser.feed(wire[i]) == proto::ParseStatus::kFrame) {
        benchmark::DoNotOptimize(proto::decode(parser.frame(), back));
      }
    }
    benchmark::DoNotOptimize(back);
  }
  if (back.target_us[5] != m.target_us[5]) state.SkipWithError("round trip mismatch");
  report_size(state, n);
}

}  // namespace

BENCHMARK(encode_set_targets)->Name("protocol/encode_set_targets");
BENCHMARK(decode_set_targets)->Name("protocol/decode_set_targets");
BENCHMARK(roundtrip_set_targets)->Name("protocol/roundtrip_set_targets");
