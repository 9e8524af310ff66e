// Writes the seed corpora of the fuzz targets: for the protocol parser every sample frame, back
// to back and alone; for the firmware core, command sessions (arm, move, heartbeats, e-stop,
// reset, config, legacy probe) behind each scenario byte. Run by ctest before the fuzzers
// (fixture fuzz_corpus), so the corpus always matches the current codec.
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "unit/link/sample_frames.hpp"

namespace fs = std::filesystem;
namespace proto = telearm::protocol;
using telearm::testing::encode_to_vector;

namespace {

using Bytes = std::vector<uint8_t>;

void write(const fs::path& dir, const std::string& name, const Bytes& bytes) {
  std::ofstream out(dir / name, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
}

void append(Bytes& to, const Bytes& more) { to.insert(to.end(), more.begin(), more.end()); }

proto::SetTargets targets(uint16_t base, bool speed) {
  proto::SetTargets m;
  for (uint8_t i = 0; i < proto::kServoCount; ++i) {
    m.target_us[i] = static_cast<uint16_t>(base + 150 * i);
    m.speed_us_per_s[i] = static_cast<uint16_t>(speed ? 200 + 100 * i : 0);
  }
  m.has_speed = speed;
  return m;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s CORPUS_ROOT\n", argv[0]);
    return 2;
  }
  const fs::path root = argv[1];
  const fs::path parser_seeds = root / "seeds" / "protocol";
  const fs::path core_seeds = root / "seeds" / "firmware";
  for (const auto& d : {parser_seeds, core_seeds, root / "work" / "protocol", root / "work" / "firmware"}) {
    fs::create_directories(d);
  }

  Bytes all;
  int n = 0;
  for (uint32_t seed = 0; seed < 3; ++seed) {
    for (const auto& s : telearm::testing::sample_frames(seed)) {
      write(parser_seeds, s.name + "_" + std::to_string(seed), s.bytes);
      append(all, s.bytes);
      ++n;
    }
  }
  write(parser_seeds, "all_back_to_back", all);

  uint8_t seq = 0;
  auto frame = [&](const auto& m) { return encode_to_vector(m, seq++); };
  std::vector<std::pair<std::string, Bytes>> sessions;
  {
    Bytes s;
    append(s, frame(proto::Arm{}));
    append(s, frame(targets(900, false)));
    for (int i = 0; i < 6; ++i) append(s, frame(proto::Heartbeat{}));
    append(s, frame(targets(1700, true)));
    append(s, frame(proto::Disarm{}));
    sessions.push_back({"arm_move_disarm", s});
  }
  {
    Bytes s;
    append(s, frame(proto::Arm{}));
    append(s, frame(targets(1000, false)));
    append(s, frame(proto::Estop{}));
    append(s, frame(proto::Arm{}));
    append(s, frame(proto::Reset{}));
    append(s, frame(proto::Arm{}));
    append(s, frame(targets(600, true)));
    sessions.push_back({"estop_reset_rearm", s});
  }
  {
    Bytes s;
    proto::ConfigSet cs;
    cs.config.watchdog_ms = 40;
    cs.config.telemetry_period_ms = 10;
    for (uint8_t i = 0; i < proto::kServoCount; ++i) {
      cs.config.servo[i] = {1000, 2000, static_cast<uint16_t>(5000 + i), 1500};
    }
    append(s, frame(cs));
    append(s, frame(proto::ConfigGet{}));
    append(s, frame(proto::Arm{}));
    append(s, frame(targets(700, false)));
    sessions.push_back({"config_then_move", s});
  }
  {
    Bytes s = {proto::kLegacyWhoAreYou};
    append(s, frame(proto::Identify{}));
    append(s, {0xFA, 80, 157, 178, 172, 68, 0});  // a thesis-protocol packet: must be ignored
    append(s, frame(proto::Arm{}));
    sessions.push_back({"legacy_probe", s});
  }
  for (const auto& [name, bytes] : sessions) {
    // Scenario byte variants: fast/slow time, default/stored config, outputs off/held at boot.
    for (uint8_t scenario : {uint8_t{0x01}, uint8_t{0x03}, uint8_t{0x0A}, uint8_t{0x1C}}) {
      Bytes input = {scenario};
      append(input, bytes);
      write(core_seeds, name + "_" + std::to_string(scenario), input);
    }
  }
  std::printf("wrote %d parser seeds and %zu firmware sessions under %s\n", n + 1,
              sessions.size() * 4, root.c_str());
  return 0;
}
