// FrameParser: every single-bit flip and every truncation of every valid frame is rejected and
// the stream recovers; random garbage, splices and false start bytes resync without losing the
// valid frames that follow; counters count exactly.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <random>
#include <vector>

#include "telearm/link/protocol/protocol.hpp"
#include "unit/link/sample_frames.hpp"

namespace proto = telearm::protocol;
using telearm::testing::encode_to_vector;
using telearm::testing::sample_frames;

namespace {

// Re-serialises a parsed frame, so delivered frames compare as byte vectors.
std::vector<uint8_t> bytes_of(const proto::Frame& f) {
  std::vector<uint8_t> out(proto::kMaxFrameSize);
  out.resize(proto::encode_frame(f, out.data(), out.size()));
  return out;
}

// Feeds a stream and drains buffered frames the way the firmware loop does.
std::vector<std::vector<uint8_t>> parse_all(proto::FrameParser& p, const std::vector<uint8_t>& in) {
  std::vector<std::vector<uint8_t>> frames;
  for (uint8_t b : in) {
    if (p.feed(b) == proto::ParseStatus::kFrame) frames.push_back(bytes_of(p.frame()));
    while (p.pending()) {
      if (p.poll() == proto::ParseStatus::kFrame) frames.push_back(bytes_of(p.frame()));
    }
  }
  return frames;
}

std::vector<uint8_t> heartbeat(uint8_t seq) { return encode_to_vector(proto::Heartbeat{}, seq); }

// Heartbeats with distinct sequence numbers: a stream tail that completes any pending
// candidate, so a swallowed frame must come out.
std::vector<uint8_t> filler(int n, std::vector<std::vector<uint8_t>>* expect) {
  std::vector<uint8_t> out;
  for (int i = 0; i < n; ++i) {
    const auto hb = heartbeat(static_cast<uint8_t>(200 + i));
    out.insert(out.end(), hb.begin(), hb.end());
    if (expect) expect->push_back(hb);
  }
  return out;
}

// Enough filler to outlast the longest possible candidate (kMaxFrameSize bytes).
constexpr int kFillerFrames = proto::kMaxFrameSize / proto::kFrameOverhead + 2;

}  // namespace

TEST(FrameParser, ParsesEverySampleAndKeepsTheFrameUntilTheNextCall) {
  for (const auto& s : sample_frames(10)) {
    proto::FrameParser p;
    const auto frames = parse_all(p, s.bytes);
    ASSERT_EQ(frames.size(), 1u) << s.name;
    EXPECT_EQ(frames[0], s.bytes) << s.name;
    EXPECT_TRUE(p.idle());
    EXPECT_EQ(p.stats().frames, 1u);
  }
}

TEST(FrameParser, BackToBackFramesAllArrive) {
  std::vector<uint8_t> stream;
  std::vector<std::vector<uint8_t>> expect;
  for (uint32_t seed = 0; seed < 5; ++seed) {
    for (const auto& s : sample_frames(seed)) {
      stream.insert(stream.end(), s.bytes.begin(), s.bytes.end());
      expect.push_back(s.bytes);
    }
  }
  proto::FrameParser p;
  EXPECT_EQ(parse_all(p, stream), expect);
  EXPECT_EQ(p.stats().crc_errors, 0u);
  EXPECT_EQ(p.stats().discarded_bytes, 0u);
}

TEST(FrameParser, EverySingleBitFlipIsRejectedAndTheStreamRecovers) {
  int cases = 0;
  for (const auto& s : sample_frames(11)) {
    for (size_t byte = 0; byte < s.bytes.size(); ++byte) {
      for (int bit = 0; bit < 8; ++bit) {
        std::vector<uint8_t> flipped = s.bytes;
        flipped[byte] = static_cast<uint8_t>(flipped[byte] ^ (1u << bit));
        proto::FrameParser p;
        // Alone, the corrupted frame never yields a frame.
        EXPECT_TRUE(parse_all(p, flipped).empty()) << s.name << " byte " << byte << " bit " << bit;
        // Followed by the intact frame and filler, exactly the intact frames come out, in order:
        // the corrupted one is neither accepted nor allowed to swallow its successors.
        proto::FrameParser q;
        std::vector<uint8_t> stream = flipped;
        stream.insert(stream.end(), s.bytes.begin(), s.bytes.end());
        std::vector<std::vector<uint8_t>> expect = {s.bytes};
        const auto tail = filler(kFillerFrames, &expect);
        stream.insert(stream.end(), tail.begin(), tail.end());
        EXPECT_EQ(parse_all(q, stream), expect) << s.name << " byte " << byte << " bit " << bit;
        ++cases;
      }
    }
  }
  EXPECT_GT(cases, 2000);
}

TEST(FrameParser, EveryTruncationIsRejectedAndTheStreamRecovers) {
  for (const auto& s : sample_frames(12)) {
    for (size_t keep = 0; keep < s.bytes.size(); ++keep) {
      const std::vector<uint8_t> cut(s.bytes.begin(), s.bytes.begin() + static_cast<long>(keep));
      proto::FrameParser p;
      EXPECT_TRUE(parse_all(p, cut).empty()) << s.name << " keep " << keep;
      // The inter-byte timeout path: abandon, then a clean frame parses at once.
      EXPECT_NE(p.abandon(), proto::ParseStatus::kFrame);
      EXPECT_TRUE(p.idle());
      EXPECT_EQ(p.stats().truncated, keep > 0 ? 1u : 0u);
      EXPECT_EQ(parse_all(p, s.bytes), std::vector<std::vector<uint8_t>>{s.bytes});
      // Without a timeout: a truncated frame spliced onto a whole one, then filler.
      proto::FrameParser q;
      std::vector<uint8_t> stream = cut;
      stream.insert(stream.end(), s.bytes.begin(), s.bytes.end());
      std::vector<std::vector<uint8_t>> expect = {s.bytes};
      const auto tail = filler(kFillerFrames, &expect);
      stream.insert(stream.end(), tail.begin(), tail.end());
      EXPECT_EQ(parse_all(q, stream), expect) << s.name << " keep " << keep;
    }
  }
}

TEST(FrameParser, LengthAboveMaximumIsAFramingErrorAtOnce) {
  proto::FrameParser p;
  EXPECT_EQ(p.feed(proto::kStartByte), proto::ParseStatus::kNeedMore);
  EXPECT_EQ(p.feed(proto::kMaxPayload + 1), proto::ParseStatus::kLengthError);
  EXPECT_EQ(p.stats().length_errors, 1u);
  EXPECT_TRUE(p.idle());
  EXPECT_EQ(parse_all(p, heartbeat(1)).size(), 1u);
}

TEST(FrameParser, FalseStartBytesInNoiseDoNotSwallowFollowingFrames) {
  // A false start byte claiming a long payload, then three short frames inside its span: after
  // its CRC fails they are rescanned and all three come out, two of them via pending()/poll().
  std::vector<uint8_t> stream = {proto::kStartByte, 20, 0x00, 0x02};
  std::vector<std::vector<uint8_t>> expect;
  for (uint8_t seq = 1; seq <= 3; ++seq) {
    const auto hb = heartbeat(seq);
    stream.insert(stream.end(), hb.begin(), hb.end());
    expect.push_back(hb);
  }
  while (stream.size() < proto::kFrameOverhead + 20u) stream.push_back(0x00);  // complete the false candidate
  proto::FrameParser p;
  EXPECT_EQ(parse_all(p, stream), expect);
  EXPECT_EQ(p.stats().crc_errors, 1u);
  EXPECT_EQ(p.stats().frames, 3u);
}

TEST(FrameParser, RandomGarbageBetweenFramesResyncs) {
  std::mt19937 rng(20141203);
  const auto samples = sample_frames(13);
  std::vector<uint8_t> stream;
  std::vector<std::vector<uint8_t>> expect;
  for (int i = 0; i < 400; ++i) {
    const int garbage = static_cast<int>(rng() % 40);
    for (int g = 0; g < garbage; ++g) {
      // Start bytes are over-represented (1 in 8) to exercise rescans.
      stream.push_back(rng() % 8 == 0 ? proto::kStartByte : static_cast<uint8_t>(rng()));
    }
    const auto& s = samples[rng() % samples.size()];
    stream.insert(stream.end(), s.bytes.begin(), s.bytes.end());
    expect.push_back(s.bytes);
  }
  const auto tail = filler(kFillerFrames, &expect);
  stream.insert(stream.end(), tail.begin(), tail.end());
  proto::FrameParser p;
  const auto got = parse_all(p, stream);
  EXPECT_EQ(got, expect);
  EXPECT_GT(p.stats().discarded_bytes, 1000u);
  EXPECT_GT(p.stats().junk_runs, 300u);
}

TEST(FrameParser, SplicedFrameHalvesNeverFormAFrame) {
  // Head of one frame glued to the tail of another (a dropped run of bytes on the wire).
  const auto samples = sample_frames(14);
  int cases = 0;
  for (const auto& a : samples) {
    for (const auto& b : samples) {
      if (&a == &b) continue;
      for (size_t cut = 1; cut < a.bytes.size(); ++cut) {
        std::vector<uint8_t> stream(a.bytes.begin(), a.bytes.begin() + static_cast<long>(cut));
        const size_t from = std::min(cut, b.bytes.size() - 1);
        stream.insert(stream.end(), b.bytes.begin() + static_cast<long>(from), b.bytes.end());
        std::vector<std::vector<uint8_t>> expect;
        // When the head shares its bytes with b's own head the splice *is* b, legitimately.
        // Likewise when b's bytes happen to complete a (its CRC's last byte coinciding).
        if (stream == b.bytes) expect.push_back(b.bytes);
        else if (stream.size() >= a.bytes.size() &&
                 std::equal(a.bytes.begin(), a.bytes.end(), stream.begin())) {
          expect.push_back(a.bytes);
        }
        const auto tail = filler(kFillerFrames, &expect);
        stream.insert(stream.end(), tail.begin(), tail.end());
        proto::FrameParser p;
        EXPECT_EQ(parse_all(p, stream), expect) << a.name << "+" << b.name << " cut " << cut;
        ++cases;
      }
    }
  }
  EXPECT_GT(cases, 1000);
}

TEST(FrameParser, CountsEachKindOfError) {
  proto::FrameParser p;
  auto bad_crc = heartbeat(1);
  bad_crc.back() ^= 0x01;
  std::vector<uint8_t> stream = {0x00, 0x11, 0x22};  // one junk run
  stream.insert(stream.end(), bad_crc.begin(), bad_crc.end());
  stream.push_back(proto::kStartByte);
  stream.push_back(0xFF);  // length error
  const auto ok = heartbeat(2);
  stream.insert(stream.end(), ok.begin(), ok.end());
  EXPECT_EQ(parse_all(p, stream).size(), 1u);
  EXPECT_EQ(p.stats().frames, 1u);
  EXPECT_EQ(p.stats().crc_errors, 1u);
  EXPECT_EQ(p.stats().length_errors, 1u);
  EXPECT_EQ(p.stats().junk_runs, 1u);  // bytes after a failed start are blamed on that failure
}

TEST(FrameParser, IdleOnlyBetweenFrames) {
  proto::FrameParser p;
  EXPECT_TRUE(p.idle());
  EXPECT_EQ(p.feed(proto::kLegacyWhoAreYou), proto::ParseStatus::kDiscarded);
  EXPECT_TRUE(p.idle());
  p.feed(proto::kStartByte);
  EXPECT_FALSE(p.idle());
  p.reset();
  EXPECT_TRUE(p.idle());
}
