// Byte-fed protocol v1 frame parser: a state machine over one caller-embedded, fixed-size buffer.
// It never allocates and never indexes past LEN. When a candidate frame fails (LEN too large,
// CRC wrong, abandoned on timeout) the bytes after its start byte are rescanned instead of being
// thrown away, so a frame hiding behind a corrupted or truncated one (a splice, a false start
// byte in noise) is still found; one byte can therefore complete a frame that began earlier,
// and a call can leave a further complete frame buffered (see pending()/poll()).
#ifndef TELEARM_LINK_PROTOCOL_FRAME_PARSER_HPP
#define TELEARM_LINK_PROTOCOL_FRAME_PARSER_HPP

#include <stddef.h>
#include <stdint.h>

#include "telearm/link/protocol/frame.hpp"
#include "telearm/link/protocol/protocol_v1.hpp"

namespace telearm {
namespace protocol {

// What one feed()/poll()/abandon() call produced. Several events can happen in one call (a CRC
// failure whose rescan then finds a frame); the call returns the most important one, in this
// order: kFrame, kCrcError, kLengthError, kTruncated, kDiscarded, kNeedMore. ParserStats counts
// every event exactly.
enum class ParseStatus : uint8_t {
  kNeedMore = 0,     // nothing complete yet
  kFrame = 1,        // frame() holds a CRC-checked frame until the next call
  kCrcError = 2,     // a complete candidate failed its CRC
  kLengthError = 3,  // a candidate's LEN exceeded kMaxPayload
  kTruncated = 4,    // abandon() gave up on a partial candidate
  kDiscarded = 5,    // bytes outside any frame were dropped while hunting for a start byte
};

struct ParserStats {
  uint32_t frames = 0;
  uint32_t crc_errors = 0;
  uint32_t length_errors = 0;
  uint32_t truncated = 0;
  uint32_t discarded_bytes = 0;  // every byte dropped while hunting, rescanned ones included
  uint32_t junk_runs = 0;        // runs of dropped bytes not already blamed on a failed candidate
};

class FrameParser {
 public:
  // Pushes one received byte and runs the state machine over everything buffered until a frame
  // completes or the bytes run out.
  ParseStatus feed(uint8_t byte) {
    append(byte);
    return run();
  }

  // Runs over bytes left unscanned when the previous call returned kFrame. Call it while
  // pending() (without new input) to drain frames that arrived back to back inside a rescan.
  ParseStatus poll() { return run(); }

  // Inter-byte timeout: a partial candidate is given up (counted as truncated) and its bytes
  // after the start byte are rescanned.
  ParseStatus abandon() {
    if (scanned_ == 0) return run();
    ++stats_.truncated;
    drop_candidate_start();
    return merge(ParseStatus::kTruncated, run());
  }

  // Bytes are buffered that have not been run through the state machine yet.
  bool pending() const { return start_ + scanned_ < end_; }
  // Nothing buffered at all: the last byte ended a frame or was dropped as junk. The firmware
  // uses this to tell a lone legacy 0xFE from a 0xFE inside a frame.
  bool idle() const { return start_ == end_; }

  const Frame& frame() const { return frame_; }
  const ParserStats& stats() const { return stats_; }

  void reset() {
    start_ = end_ = scanned_ = 0;
    in_junk_ = false;
  }

 private:
  static constexpr uint8_t kCapacity = kMaxFrameSize;

  static uint8_t rank(ParseStatus s) {
    switch (s) {
      case ParseStatus::kFrame: return 6;
      case ParseStatus::kCrcError: return 5;
      case ParseStatus::kLengthError: return 4;
      case ParseStatus::kTruncated: return 3;
      case ParseStatus::kDiscarded: return 2;
      case ParseStatus::kNeedMore: return 1;
    }
    return 0;
  }
  static ParseStatus merge(ParseStatus a, ParseStatus b) { return rank(a) >= rank(b) ? a : b; }

  void append(uint8_t byte) {
    if (end_ == kCapacity) compact();
    if (end_ == kCapacity) {
      // Unreachable while the invariant "held bytes <= one maximal frame" holds (a candidate is
      // resolved the moment it reaches its declared length); kept so a logic error degrades to
      // a lost byte, never to an out-of-bounds write.
      ++stats_.discarded_bytes;
      ++start_;
      scanned_ = 0;
      compact();
    }
    buf_[end_++] = byte;
  }

  void compact() {
    if (start_ == 0) return;
    uint8_t n = 0;
    for (uint8_t i = start_; i < end_; ++i) buf_[n++] = buf_[i];
    end_ = n;
    start_ = 0;
  }

  // The candidate at buf_[start_] failed: drop its start byte and hunt for the next one among
  // the bytes that followed it. Those bytes are not a new junk run: the failure was counted.
  void drop_candidate_start() {
    ++start_;
    scanned_ = 0;
    in_junk_ = true;
  }

  ParseStatus run() {
    ParseStatus result = ParseStatus::kNeedMore;
    while (start_ + scanned_ < end_) {
      const uint8_t byte = buf_[start_ + scanned_];
      if (scanned_ == 0) {
        if (byte != kStartByte) {
          ++stats_.discarded_bytes;
          if (!in_junk_) ++stats_.junk_runs;
          in_junk_ = true;
          ++start_;
          result = merge(result, ParseStatus::kDiscarded);
          continue;
        }
        in_junk_ = false;
        scanned_ = 1;
        continue;
      }
      if (scanned_ == 1 && byte > kMaxPayload) {
        ++stats_.length_errors;
        drop_candidate_start();
        result = merge(result, ParseStatus::kLengthError);
        continue;
      }
      ++scanned_;
      // LEN (buf_[start_ + 1]) is known once scanned_ >= 2; <= kMaxPayload was checked above.
      if (scanned_ >= kFrameOverhead &&
          scanned_ == static_cast<uint8_t>(kFrameOverhead + buf_[start_ + 1])) {
        const uint8_t* f = buf_ + start_;
        const uint8_t length = f[1];
        if (!frame_crc_ok(f)) {
          ++stats_.crc_errors;
          drop_candidate_start();
          result = merge(result, ParseStatus::kCrcError);
          continue;
        }
        frame_.length = length;
        frame_.seq = f[2];
        frame_.type = f[3];
        for (uint8_t i = 0; i < length; ++i) frame_.payload[i] = f[kHeaderSize + i];
        start_ = static_cast<uint8_t>(start_ + scanned_);
        scanned_ = 0;
        if (start_ == end_) start_ = end_ = 0;
        ++stats_.frames;
        return ParseStatus::kFrame;
      }
    }
    if (start_ == end_) start_ = end_ = 0;
    return result;
  }

  uint8_t buf_[kCapacity] = {};
  uint8_t start_ = 0;    // first held byte (a start byte while scanned_ > 0)
  uint8_t end_ = 0;      // one past the last held byte
  uint8_t scanned_ = 0;  // bytes of the candidate at start_ already checked
  bool in_junk_ = false;
  Frame frame_;
  ParserStats stats_;
};

}  // namespace protocol
}  // namespace telearm

#endif
