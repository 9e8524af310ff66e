// `telearm calibrate --import-lerobot / --export-lerobot` and `--calibration LEROBOT.json` as real
// subprocesses: a LeRobot file imports to telearm's calibration (bus fields per joint) and exports
// back to the same file; a garbage file is refused naming the motor and the field; `telearm
// script --robot bussim --calibration LEROBOT.json` runs the SO-101 within the file's ranges.
#include "run_command.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

using nlohmann::json;
using telearm::testing::run_command;

namespace {

std::filesystem::path temp_dir(const std::string& tag) {
  const auto d = std::filesystem::temp_directory_path() / ("telearm_lerobot_" + tag + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

json lerobot_file() {
  return json{{"shoulder_pan", {{"id", 1}, {"drive_mode", 0}, {"homing_offset", 100}, {"range_min", 900}, {"range_max", 3100}}},
              {"shoulder_lift", {{"id", 2}, {"drive_mode", 1}, {"homing_offset", -150}, {"range_min", 1000}, {"range_max", 3000}}},
              {"elbow_flex", {{"id", 3}, {"drive_mode", 0}, {"homing_offset", 60}, {"range_min", 1200}, {"range_max", 2800}}},
              {"wrist_flex", {{"id", 4}, {"drive_mode", 0}, {"homing_offset", 0}, {"range_min", 1100}, {"range_max", 3100}}},
              {"wrist_roll", {{"id", 5}, {"drive_mode", 0}, {"homing_offset", 0}, {"range_min", 100}, {"range_max", 3995}}},
              {"gripper", {{"id", 6}, {"drive_mode", 0}, {"homing_offset", 30}, {"range_min", 1500}, {"range_max", 2900}}}};
}

std::vector<json> json_lines(const std::string& text) {
  std::vector<json> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);)
    if (!line.empty() && line[0] == '{') out.push_back(json::parse(line));
  return out;
}

TEST(LerobotCli, ImportThenExportGivesBackTheFile) {
  const auto dir = temp_dir("roundtrip");
  std::ofstream(dir / "lerobot.json") << lerobot_file().dump(2);
  const auto imp = run_command("calibrate --model so101 --import-lerobot " + (dir / "lerobot.json").string() + " -o " + (dir / "telearm.json").string());
  ASSERT_EQ(imp.exit_code, 0) << imp.out << imp.err;
  EXPECT_NE(imp.out.find("shoulder_lift  <- motor shoulder_lift  id   2  drive_mode 1"), std::string::npos) << imp.out;
  std::ifstream in(dir / "telearm.json");
  ASSERT_TRUE(in);
  const json cal = json::parse(in);
  EXPECT_EQ(cal["telearm_calibration"], 1);
  ASSERT_EQ(cal["joints"].size(), 5u);
  EXPECT_EQ(cal["joints"][1]["bus"]["drive_mode"], 1);
  EXPECT_EQ(cal["joints"][2]["bus"]["range_max_tick"], 2800);
  EXPECT_EQ(cal["gripper_bus"]["id"], 6);
  const auto exp = run_command("calibrate --model so101 --calibration " + (dir / "telearm.json").string() + " --export-lerobot " +
                               (dir / "back.json").string());
  ASSERT_EQ(exp.exit_code, 0) << exp.out << exp.err;
  std::ifstream back(dir / "back.json");
  ASSERT_TRUE(back);
  EXPECT_EQ(json::parse(back), lerobot_file());
  // Both at once is refused by the parser.
  const auto both = run_command("calibrate --model so101 --import-lerobot a.json --export-lerobot b.json");
  EXPECT_NE(both.exit_code, 0);
  EXPECT_NE(both.err.find("excludes"), std::string::npos) << both.err;
  std::filesystem::remove_all(dir);
}

TEST(LerobotCli, GarbageFilesAreRefusedNamingMotorAndField) {
  const auto dir = temp_dir("garbage");
  json f = lerobot_file();
  f["elbow_flex"]["range_min"] = 1200.5;
  std::ofstream(dir / "bad.json") << f.dump();
  const auto r = run_command("calibrate --model so101 --import-lerobot " + (dir / "bad.json").string() + " -o " + (dir / "out.json").string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("motor 'elbow_flex': field 'range_min' must be an integer 0..4095, got 1200.5"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "out.json"));
  // The same file given to --calibration: detected as LeRobot's, refused the same way.
  const auto s = run_command("script --robot sim --state-hz 0 --model so101 --calibration " + (dir / "bad.json").string(), "");
  EXPECT_NE(s.exit_code, 0);
  EXPECT_NE(s.err.find("motor 'elbow_flex': field 'range_min'"), std::string::npos) << s.err;
  // A motor the model has no joint for.
  json g = lerobot_file();
  g["elbow"] = g["elbow_flex"];
  g.erase("elbow_flex");
  g["extra"] = {{"id", 9}, {"drive_mode", 0}, {"homing_offset", 0}, {"range_min", 1}, {"range_max", 2}};
  std::ofstream(dir / "extra.json") << g.dump();
  const auto e = run_command("calibrate --model so101 --import-lerobot " + (dir / "extra.json").string() + " -o " + (dir / "out.json").string());
  EXPECT_NE(e.exit_code, 0);
  EXPECT_NE(e.err.find("has no joint for: 'extra (id 9)'"), std::string::npos) << e.err;
  std::filesystem::remove_all(dir);
}

// --calibration takes the LeRobot file directly: the SO-101 on telearm-bussim moves inside
// elbow_flex's range (+-70.33 deg from 1200..2800, less the Station's 2 deg margin) and a target
// beyond it is refused.
TEST(LerobotCli, ScriptOnBussimWithALerobotFile) {
  const auto dir = temp_dir("script");
  std::ofstream(dir / "lerobot.json") << lerobot_file().dump();
  const std::string script =
      "{\"type\":\"arm\"}\n"
      "{\"type\":\"joint_target\",\"deg\":[10,-10,65,5,20]}\n"
      "{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":8}\n"
      "{\"type\":\"joint_target\",\"deg\":[10,-10,75,5,20]}\n";
  const auto r = run_command("script --robot bussim --state-hz 0 --model so101 --calibration " + (dir / "lerobot.json").string(), script);
  std::vector<json> replies, states;
  for (const json& j : json_lines(r.out)) (j["type"] == "state" ? states : replies).push_back(j);
  ASSERT_EQ(replies.size(), 4u) << r.out << r.err;
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(replies[static_cast<std::size_t>(i)]["ok"].get<bool>()) << replies[static_cast<std::size_t>(i)].dump();
  EXPECT_FALSE(replies[3]["ok"].get<bool>());
  EXPECT_NE(replies[3].value("error", std::string()).find("outside the joint's range [-68.33, 68.33] deg"), std::string::npos) << replies[3].dump();
  ASSERT_FALSE(states.empty()) << r.out;
  EXPECT_NEAR(states.back()["q_measured_deg"][2].get<double>(), 65, 0.5) << states.back().dump();
  std::filesystem::remove_all(dir);
}

}  // namespace
