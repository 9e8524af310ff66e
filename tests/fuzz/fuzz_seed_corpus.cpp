// Writes the seed corpora of the fuzz targets: for the protocol parser every sample frame, back
// to back and alone; for the firmware core, command sessions (arm, move, heartbeats, e-stop,
// reset, config, legacy probe) behind each scenario byte; for the script line decoder, operator
// messages from docs/api.md and one line of each bad class it refuses; for the serial IMU line
// parser, lines of both formats. Run by ctest before the fuzzers (fixture fuzz_corpus), so the
// corpus always matches the current codec.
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
  const fs::path script_seeds = root / "seeds" / "script";
  const fs::path bus_seeds = root / "seeds" / "bus";
  for (const auto& d : {parser_seeds, core_seeds, script_seeds, bus_seeds, root / "work" / "protocol", root / "work" / "firmware", root / "work" / "script", root / "work" / "bus"}) {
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
  // Script lines (docs/api.md), good and bad; a file is one line as the runner hands it over.
  std::string nested;
  nested.append(70, '[').append(70, ']');
  std::string e_acute = "{\"type\":\"heartbeat\",\"note\":\"";
  for (int i = 0; i < 60; ++i) e_acute += "\xc3\xa9";
  const std::vector<std::pair<std::string, std::string>> lines = {
      {"arm", R"({"type":"arm","id":1})"},
      {"joint_target", R"({"type":"joint_target","deg":[20,80,10,90,0],"t_s":0.5})"},
      {"tool_pose", R"({"type":"tool_pose","position_mm":[200,0,150],"zyx_deg":[0,-90,0],"id":"p1"})"},
      {"wait", R"({"type":"wait","s":1.5})"},
      {"wait_until", R"({"type":"wait_until","state":"HOLD","timeout_s":5})"},
      {"scene_add", R"({"type":"scene_add","item":{"kind":"keep_out_box","min_mm":[100,-50,0],"max_mm":[150,50,80]}})"},
      {"waypoints_set", R"({"type":"waypoints_set","waypoints":[{"deg":[0,90,0,90,0]},{"position_mm":[200,0,150],"zyx_deg":[0,0,0]}]})"},
      {"record", "{\"type\":\"record\",\"action\":\"start\",\"note\":\"\u00e9t\u00e9 \xf0\x9f\x98\x80 \\ud83d\\ude00\"}"},
      {"overflow", R"({"type":"joint_target","deg":[1e999,80,10,90,0]})"},
      {"nan", R"({"type":"joint_target","deg":[NaN,-Infinity,10,90,0]})"},
      {"bad_utf8", "{\"type\":\"record\",\"note\":\"\xff\xfe\xc3\"}"},
      {"deep", nested},
      {"t_s_huge", R"({"type":"heartbeat","t_s":1e10})"},
      {"cut_multibyte", e_acute},
      {"not_json", "not json {\"type\":"},
  };
  for (const auto& [name, text] : lines) write(script_seeds, name, Bytes(text.begin(), text.end()));
  std::printf("wrote %d parser seeds, %zu firmware sessions and %zu script lines under %s\n", n + 1,
              sessions.size() * 4, lines.size(), root.c_str());
  // Bus servo packets (docs/bus-servos.md): the e-Manual's Protocol 2.0 status and instruction
  // examples, and Feetech-format packets, alone and back to back.
  const std::vector<std::pair<std::string, Bytes>> bus = {
      {"dxl_ping_status", {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26, 0x65, 0x5D}},
      {"dxl_read_status", {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x08, 0x00, 0x55, 0x00, 0xA6, 0x00, 0x00, 0x00, 0x8C, 0xC0}},
      {"dxl_sync_read", {0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x09, 0x00, 0x82, 0x84, 0x00, 0x04, 0x00, 0x01, 0x02, 0xCE, 0xFA}},
      {"dxl_write_status", {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x04, 0x00, 0x55, 0x00, 0xA1, 0x0C}},
      {"ft_read_status", {0xFF, 0xFF, 0x01, 0x03, 0x00, 0x20, 0xDB}},
      {"ft_error_status", {0xFF, 0xFF, 0x00, 0x02, 0x08, 0xF5}},
      {"ft_sync_write", {0xFF, 0xFF, 0xFE, 0x18, 0x83, 0x1E, 0x04, 0x00, 0x10, 0x00, 0x50, 0x01, 0x01, 0x20, 0x02, 0x60,
                         0x03, 0x02, 0x30, 0x00, 0x70, 0x01, 0x03, 0x20, 0x02, 0x80, 0x03, 0x12}},
  };
  Bytes bus_all;
  for (const auto& [name, bytes] : bus) {
    write(bus_seeds, name, bytes);
    append(bus_all, bytes);
  }
  write(bus_seeds, "all_back_to_back", bus_all);
  // Serial IMU lines (docs/input-imu.md): the MinIMU-9 AHRS firmware's "!ANG:" output (plain, with
  // its debug fields, its banner) and both spellings of the quaternion line.
  const fs::path imu_seeds = root / "seeds" / "imu";
  fs::create_directories(imu_seeds);
  fs::create_directories(root / "work" / "imu");
  const std::vector<std::pair<std::string, std::string>> imu = {
      {"ang", "!ANG:1.23,-4.56,178.90\r"},
      {"ang_an", "!ANG:0.12,-0.50,-91.37,AN:12,-3,4,5,6,255,100.00,-20.00,300.00"},
      {"ang_dcm", "!ANG:-179.99,89.99,0.00,DCM:1.00,0.00,0.00,0.00,1.00,0.00,0.00,0.00,1.00"},
      {"ang_full_precision", "!ANG:12.345678901234567,-33.000000000000007,147.75"},
      {"banner", "Pololu MinIMU-9 + Arduino AHRS"},
      {"quat_space", "Q 0.70710678118654757 0 0 0.70710678118654757"},
      {"quat_comma", "q,0.9238795,0.3826834,0,0"},
      {"quat_mixed", "Q 1, 0,\t0 , 0"},
      {"quat_unnormalised", "Q 1.04 0 0 0"},
      {"ang_bad_field", "!ANG:12.5,abc,3.0"},
      {"quat_short", "Q 1 0 0"},
  };
  for (const auto& [name, text] : imu) write(imu_seeds, name, Bytes(text.begin(), text.end()));
  return 0;
}
