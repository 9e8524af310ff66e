// libFuzzer target: the protocol v1 parser and decoders on arbitrary bytes. Checks that the
// parser never fabricates a frame (every frame it returns occurs byte for byte in the input),
// never reports a payload beyond the maximum, counts exactly, and that a frame decodes as at
// most one message type whose re-encoding is the identical frame.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "fuzz/fuzz_invariant.hpp"
#include "telearm/link/protocol/protocol.hpp"

namespace proto = telearm::protocol;

namespace {

std::vector<uint8_t> reencode(const proto::Frame& f) {
  std::vector<uint8_t> out(proto::kMaxFrameSize);
  proto::FrameWriter w(out.data(), out.size(), f.seq, static_cast<proto::MsgType>(f.type));
  for (uint8_t i = 0; i < f.length; ++i) w.u8(f.payload[i]);
  out.resize(w.finish());
  return out;
}

template <class Msg>
int check_decode(const proto::Frame& f, const std::vector<uint8_t>& bytes) {
  Msg m{};
  if (proto::decode(f, m) != proto::DecodeStatus::kOk) return 0;
  std::vector<uint8_t> again(proto::kMaxFrameSize);
  again.resize(proto::encode(m, f.seq, again.data(), again.size()));
  INVARIANT(again == bytes, "decoded message of type 0x%02x does not re-encode to its frame", f.type);
  return 1;
}

void check_frame(const proto::Frame& f, const uint8_t* data, size_t size) {
  INVARIANT(f.length <= proto::kMaxPayload, "length %u", f.length);
  const std::vector<uint8_t> bytes = reencode(f);
  INVARIANT(!bytes.empty(), "frame does not re-encode");
  INVARIANT(std::search(data, data + size, bytes.begin(), bytes.end()) != data + size,
            "parser returned a frame (type 0x%02x, %u bytes) that is not in the input", f.type,
            static_cast<unsigned>(bytes.size()));
  int ok = 0;
  ok += check_decode<proto::Identify>(f, bytes);
  ok += check_decode<proto::Heartbeat>(f, bytes);
  ok += check_decode<proto::Disarm>(f, bytes);
  ok += check_decode<proto::Estop>(f, bytes);
  ok += check_decode<proto::Reset>(f, bytes);
  ok += check_decode<proto::ConfigGet>(f, bytes);
  ok += check_decode<proto::Arm>(f, bytes);
  ok += check_decode<proto::SetTargets>(f, bytes);
  ok += check_decode<proto::ConfigSet>(f, bytes);
  ok += check_decode<proto::IdentifyReply>(f, bytes);
  ok += check_decode<proto::Ack>(f, bytes);
  ok += check_decode<proto::Nack>(f, bytes);
  ok += check_decode<proto::Telemetry>(f, bytes);
  ok += check_decode<proto::ConfigReply>(f, bytes);
  ok += check_decode<proto::LeaderSample>(f, bytes);
  INVARIANT(ok <= 1, "frame type 0x%02x decodes as %d message types", f.type, ok);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  proto::FrameParser parser;
  uint32_t frames = 0;
  auto handle = [&](proto::ParseStatus s) {
    if (s == proto::ParseStatus::kFrame) {
      ++frames;
      check_frame(parser.frame(), data, size);
    }
  };
  for (size_t i = 0; i < size; ++i) {
    handle(parser.feed(data[i]));
    while (parser.pending()) handle(parser.poll());
  }
  // End of input as an inter-byte timeout: whatever is left is abandoned and rescanned.
  for (int guard = 0; !parser.idle() && guard < proto::kMaxFrameSize + 1; ++guard) {
    handle(parser.abandon());
    while (parser.pending()) handle(parser.poll());
  }
  INVARIANT(parser.idle(), "parser not idle after abandoning everything");
  INVARIANT(parser.stats().frames == frames, "stats frames %u, seen %u", parser.stats().frames, frames);
  return 0;
}
