// A decoded protocol v1 frame plus the two bounded cursors every message codec is built from:
// FrameWriter (header, little-endian fields, CRC, straight into a caller buffer) and
// PayloadReader (little-endian fields out of a frame, never reading past LEN).
#ifndef TELEARM_LINK_PROTOCOL_FRAME_HPP
#define TELEARM_LINK_PROTOCOL_FRAME_HPP

#include <stddef.h>
#include <stdint.h>

#include "telearm/link/protocol/crc32c.hpp"
#include "telearm/link/protocol/protocol_v1.hpp"

namespace telearm {
namespace protocol {

// CRC of a frame laid out at f (f[1] = LEN): over LEN, SEQ, TYPE and the payload.
inline uint32_t frame_crc(const uint8_t* f) {
  return crc32c(f + 1, static_cast<size_t>(kHeaderSize - 1 + f[1]));
}

// Writes the CRC after the payload of the frame at f (f[1] = LEN <= kMaxPayload, room for it):
// for code that edits a frame's bytes in place (test proxies) and for FrameWriter.
inline void write_frame_crc(uint8_t* f) {
  const uint32_t crc = frame_crc(f);
  uint8_t* wire = f + kHeaderSize + f[1];
  for (uint8_t i = 0; i < kCrcSize; ++i) wire[i] = static_cast<uint8_t>(crc >> (8 * i));
}

// True when the kCrcSize little-endian bytes after the payload match. f[1] must already be
// known to be <= kMaxPayload and the whole frame present.
inline bool frame_crc_ok(const uint8_t* f) {
  const uint8_t* wire = f + kHeaderSize + f[1];
  uint32_t stored = 0;
  for (uint8_t i = 0; i < kCrcSize; ++i) stored |= static_cast<uint32_t>(wire[i]) << (8 * i);
  return stored == frame_crc(f);
}

// One frame whose CRC checked. `type` is kept raw so a frame of an unknown type can still be
// NACKed with its own sequence number.
struct Frame {
  uint8_t seq = 0;
  uint8_t type = 0;
  uint8_t length = 0;  // payload bytes, <= kMaxPayload
  uint8_t payload[kMaxPayload] = {};
};

// Writes one frame into out[0..capacity). Fields go straight to their final place; finish()
// fills LEN and the CRC. Any write past the capacity or past kMaxPayload marks the writer
// failed and finish() then returns 0, so callers need one check, at the end.
class FrameWriter {
 public:
  FrameWriter(uint8_t* out, size_t capacity, uint8_t seq, MsgType type)
      : out_(out), capacity_(capacity), ok_(capacity >= kFrameOverhead && out != nullptr) {
    if (ok_) {
      out_[0] = kStartByte;
      out_[1] = 0;
      out_[2] = seq;
      out_[3] = static_cast<uint8_t>(type);
    }
  }

  void u8(uint8_t v) {
    // The byte and the CRC after it must both fit.
    if (!ok_ || length_ >= kMaxPayload ||
        static_cast<size_t>(kHeaderSize) + length_ + 1u + kCrcSize > capacity_) {
      ok_ = false;
      return;
    }
    out_[kHeaderSize + length_] = v;
    ++length_;
  }
  void u16(uint16_t v) {
    u8(static_cast<uint8_t>(v & 0xFFu));
    u8(static_cast<uint8_t>(v >> 8));
  }
  void u32(uint32_t v) {
    u16(static_cast<uint16_t>(v & 0xFFFFu));
    u16(static_cast<uint16_t>(v >> 16));
  }

  // Total frame length in bytes, or 0 if anything did not fit.
  TELEARM_NODISCARD size_t finish() {
    if (!ok_) return 0;
    out_[1] = length_;
    write_frame_crc(out_);
    return static_cast<size_t>(kFrameOverhead + length_);
  }

 private:
  uint8_t* out_;
  size_t capacity_;
  uint8_t length_ = 0;
  bool ok_;
};

// Serialises a Frame (e.g. one received, to forward or re-inject it) with its CRC; the frame
// length, or 0 if it does not fit or f.length > kMaxPayload.
inline size_t encode_frame(const Frame& f, uint8_t* out, size_t capacity) {
  if (f.length > kMaxPayload) return 0;
  FrameWriter w(out, capacity, f.seq, static_cast<MsgType>(f.type));
  for (uint8_t i = 0; i < f.length; ++i) w.u8(f.payload[i]);
  return w.finish();
}

// Reads little-endian fields from a frame's payload. Reading past LEN yields 0 and marks the
// reader failed; decoders check ok() and at_end() once, after reading every field.
class PayloadReader {
 public:
  explicit PayloadReader(const Frame& frame) : frame_(frame) {}

  uint8_t u8() {
    if (pos_ >= frame_.length) {
      ok_ = false;
      return 0;
    }
    return frame_.payload[pos_++];
  }
  uint16_t u16() {
    const uint16_t lo = u8();
    const uint16_t hi = u8();
    return static_cast<uint16_t>(lo | (hi << 8));
  }
  uint32_t u32() {
    const uint32_t lo = u16();
    const uint32_t hi = u16();
    return lo | (hi << 16);
  }

  bool ok() const { return ok_; }
  bool at_end() const { return pos_ == frame_.length; }
  uint8_t remaining() const { return static_cast<uint8_t>(frame_.length - pos_); }

 private:
  const Frame& frame_;
  uint8_t pos_ = 0;
  bool ok_ = true;
};

}  // namespace protocol
}  // namespace telearm

#endif
