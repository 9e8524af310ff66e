// The firmware core behind a hostile link, on the host HAL: 100k SET_TARGETS frames with
// seeded random bit flips, dropped bytes, duplicated frames, splices and junk. Whatever arrives,
// the device may only ever adopt a target set the host actually sent (every frame carries a
// fresh random set, so a corrupted frame accepted as valid would show up as a set nobody sent),
// and it must keep accepting the intact frames (the parser resynchronises, the link survives).
// Note that a damaged frame can still deliver the host's own targets: a dropped CRC byte replaced
// by the next frame's start byte passes when that byte happens to match (1 in 256).
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <cstdint>
#include <random>
#include <set>
#include <vector>

#include "unit/firmware/firmware_rig.hpp"

namespace proto = telearm::protocol;
using telearm::testing::FirmwareRig;
using telearm::testing::frame_bytes;

namespace {

using Targets = std::array<uint16_t, proto::kServoCount>;

Targets targets_of(FirmwareRig& rig) {
  Targets t{};
  for (uint8_t i = 0; i < proto::kServoCount; ++i) t[i] = rig.fw().target_us(i);
  return t;
}

}  // namespace

TEST(CorruptedLink, OnlyIntactFramesEverMoveTheArm) {
  FirmwareRig rig;
  rig.arm();
  std::mt19937 rng(0x7e1ea);
  std::uniform_int_distribution<int> pulse(600, 2400);  // inside the default limits: no clamping
  std::set<Targets> commanded = {targets_of(rig)};
  std::vector<uint8_t> previous = frame_bytes(proto::Heartbeat{}, 0);
  const int kFrames = 100000;
  int intact = 0, damaged = 0, duplicates = 0;
  uint8_t seq = 0;
  for (int n = 0; n < kFrames; ++n) {
    proto::SetTargets m;
    Targets t{};
    for (auto& u : t) u = static_cast<uint16_t>(pulse(rng));
    for (uint8_t i = 0; i < proto::kServoCount; ++i) m.target_us[i] = t[i];
    std::vector<uint8_t> bytes = frame_bytes(m, seq++);
    const std::vector<uint8_t> clean = bytes;
    switch (rng() % 8) {
      case 0:  // one to three bit flips
        for (int k = 1 + static_cast<int>(rng() % 3); k > 0; --k) {
          bytes[rng() % bytes.size()] ^= static_cast<uint8_t>(1u << (rng() % 8));
        }
        break;
      case 1:  // a dropped byte
        bytes.erase(bytes.begin() + static_cast<long>(rng() % bytes.size()));
        break;
      case 2:  // splice: the head of this frame, the tail of the previous one
        bytes.resize(1 + rng() % (bytes.size() - 1));
        bytes.insert(bytes.end(), previous.begin() + static_cast<long>(bytes.size() % previous.size()),
                     previous.end());
        break;
      case 3:  // junk before it (start bytes included)
        for (int k = static_cast<int>(rng() % 6); k > 0; --k) {
          rig.send_raw({rng() % 3 == 0 ? proto::kStartByte : static_cast<uint8_t>(rng())});
        }
        break;
      case 4:  // sent twice (a duplicate is a valid frame, and carries the same targets)
        rig.send_raw(bytes);
        ++duplicates;
        break;
      default:
        break;
    }
    commanded.insert(t);
    if (bytes == clean) {
      ++intact;
    } else {
      ++damaged;
    }
    previous = clean;
    rig.send_raw(bytes);
    rig.run_ms(2);  // 500 frames/s, about what 115200 baud carries
    ASSERT_TRUE(commanded.count(targets_of(rig)))
        << "frame " << n << ": the device adopted targets the host never sent";
    ASSERT_EQ(rig.fw().state(), proto::DeviceState::kArmed) << "frame " << n;
  }
  rig.replies();  // drop the ACK stream
  const proto::Telemetry t = rig.fw().telemetry();
  EXPECT_GT(damaged, kFrames / 4);
  EXPECT_GT(t.crc_errors + t.framing_errors, static_cast<uint32_t>(damaged) / 2);
  // Intact frames get through: all of them except those a preceding corrupted candidate delayed
  // past the next frame (they arrive late, not never) — at least 95 %. (A few damaged ones count
  // too: splices that re-create the previous frame, dropped CRC bytes matched by chance.)
  EXPECT_GE(t.good_frames, static_cast<uint32_t>(intact + duplicates) * 95 / 100);
  std::printf("intact %d, duplicates %d, damaged %d -> good %u, crc errors %u, framing errors %u\n",
              intact, duplicates, damaged, t.good_frames, t.crc_errors, t.framing_errors);
}
