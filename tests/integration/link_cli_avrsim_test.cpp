// link_cli_avrsim_test.cpp — `telearm move` end to end (label integration): against the real
// firmware through `--robot avrsim` (the CLI starts and stops the simulator itself), and against
// the re-created thesis controller (fixtures/thesis_firmware.c) at 9600 baud through
// `--robot legacy:PTY`; plus argument errors that must exit 2 without motion.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <future>

#include "link_test_support.hpp"
#include "run_command.hpp"

namespace telearm::test {
namespace {

using telearm::testing::run_command;
using telearm::testing::run_command_env;

TEST(LinkCli, MoveRobotAvrsimReachesTheMappedPulsesAndExits0) {
  const auto log = std::filesystem::temp_directory_path() / ("telearm_move_" + std::to_string(getpid()) + ".jsonl");
  std::filesystem::remove(log);
  const auto r = run_command("move --robot avrsim --servo-deg 100 80 60 120 30 10 --avrsim-log " + log.string());
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  EXPECT_NE(r.out.find("moved"), std::string::npos) << r.out;
  // The simulator's own measurement, not the device's telemetry: the last pulses it reported.
  std::ifstream in(log);
  std::string line;
  std::optional<PulseSample> last;
  int lines = 0;
  while (std::getline(in, line)) {
    if (auto s = to_sample(nlohmann::json::parse(line))) last = s, ++lines;
  }
  ASSERT_TRUE(last) << "no pulses logged";
  EXPECT_GT(lines, 20);
  const double deg[6] = {100, 80, 60, 120, 30, 10};
  for (std::size_t i = 0; i < 6; ++i)
    EXPECT_NEAR(last->us[i].value_or(-1), v1_pulse_for_deg(deg[i]), 2) << "servo " << i;
  std::filesystem::remove(log);
}

// `telearm calibrate` on the real firmware: jog the base to two reference poses, the second one
// showing the joint reversed; the saved file has the fitted map, the simulator measured the
// pulses the references were read from, and a later start loads the saved calibration.
TEST(LinkCli, CalibrateRecordsReferencesFromTheFirmwaresPulsesAndSaves) {
  const auto dir = std::filesystem::temp_directory_path() / ("telearm_calibrate_" + std::to_string(getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const auto log = dir / "avrsim.jsonl";
  const std::string env = "XDG_DATA_HOME=" + (dir / "xdg").string() + " ";
  const std::string cmd = std::string(TELEARM_CLI) + " calibrate --robot avrsim --avrsim-report-hz 50 --avrsim-log " + log.string();
  // Base (joint 0, servo 80 deg at q = 0) to +10 deg: the operator calls that 0; then to +40
  // deg (servo 120), which they see at -30: the servo turns the base the other way.
  auto r = run_command_env(env, cmd, "joint 0\ngoto 10\nref 0\n+30\nref -30\nbogus\nsave\n");
  EXPECT_EQ(r.exit_code, 1) << "one refused line: " << r.out << r.err;
  EXPECT_NE(r.out.find("REVERSED"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("! expected joint, +, -"), std::string::npos) << r.out;
  const auto saved = dir / "xdg" / "telearm" / "calibration-thesis-5dof.json";
  std::ifstream in(saved);
  ASSERT_TRUE(in) << r.out << r.err;
  const nlohmann::json cal = nlohmann::json::parse(in);
  EXPECT_EQ(cal["joints"][0]["sign"], -1);
  EXPECT_NEAR(cal["joints"][0]["scale"].get<double>(), 1, 0.01);
  EXPECT_NEAR(cal["joints"][0]["offset_servo_deg"].get<double>(), 90, 0.15);
  EXPECT_EQ(cal["joints"][1]["offset_servo_deg"], -10) << "other joints untouched (servo 80 deg at q = 90)";
  // The simulator's own measurement: the base servo was last held at the 120 deg pulse.
  std::ifstream lf(log);
  std::string line;
  std::optional<PulseSample> last;
  while (std::getline(lf, line))
    if (auto s = to_sample(nlohmann::json::parse(line))) last = s;
  ASSERT_TRUE(last);
  EXPECT_NEAR(last->us[0].value_or(-1), v1_pulse_for_deg(120), 2);
  // Unsaved references are reported and exit 1; the saved calibration is the start next time.
  r = run_command_env(env, cmd, "ref 5\nquit\n");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("calibration from " + saved.string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("NOT saved"), std::string::npos) << r.err;
  std::filesystem::remove_all(dir);
}

TEST(LinkCli, MoveRejectsBadArgumentsWithExit2AndAMessage) {
  auto r = run_command("move --robot avrsim --servo-deg 100 80 60");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("expected 6 angles"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("got 3"), std::string::npos) << r.err;
  r = run_command("move --robot avrsim --servo-deg 100 80 60 120 30 190");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("0..180"), std::string::npos) << r.err;
  r = run_command("move --robot usb:/dev/ttyACM0 --servo-deg 1 2 3 4 5 6");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("serial:DEV"), std::string::npos) << r.err;
  r = run_command("move --robot avrsim --deg 0 0 0 0 0 100");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("expected 5 joint angles"), std::string::npos) << r.err;
  r = run_command("move --robot avrsim --deg 0 90 0 -60 0");  // wrist pitch reaches -15..165 with the thesis calibration
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("joint 4 (wrist_pitch)"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("-15.0..165.0"), std::string::npos) << r.err;
  r = run_command("move --robot avrsim --deg 0 0 0 0 0 --servo-deg 1 2 3 4 5 6");
  EXPECT_EQ(r.exit_code, 2);
  r = run_command("link-stats --robot legacy:/dev/null");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("thesis protocol"), std::string::npos) << r.err;
}

TEST(LinkCli, MoveToAMissingSerialDeviceFailsWithExit1NamingIt) {
  const auto r = run_command("move --robot serial:/dev/telearm-no-such-port --servo-deg 90 90 90 90 90 90");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("/dev/telearm-no-such-port"), std::string::npos) << r.err;
}

TEST(LinkCli, LinkStatsReportsRttAndDeviceCountersAsJson) {
  const auto r = run_command("link-stats --robot avrsim --seconds 1 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_GE(j["rtt_ms"]["samples"].get<int>(), 30);
  EXPECT_GT(j["rtt_ms"]["p50"].get<double>(), 0.0);
  EXPECT_LE(j["rtt_ms"]["p50"].get<double>(), j["rtt_ms"]["p99"].get<double>());
  EXPECT_EQ(j["host"]["timeouts"].get<int>(), 0);
  EXPECT_GT(j["device_counters"]["good_frames"].get<int>(), 30);
  EXPECT_EQ(j["device_counters"]["crc_errors"].get<int>(), 0);
}

TEST(LinkCli, MoveLegacyDrivesTheThesisControllerAt9600Baud) {
  AvrsimProcess sim(TELEARM_AVRSIM_EXE, {"--elf", THESIS_FIRMWARE_ELF, "--speed", "1", "--report-hz", "50"});
  const std::string pty = start_sim(sim);
  const int deg[6] = {100, 80, 60, 120, 30, 10};
  std::vector<PulseSample> samples;
  // Its own boot behaviour first: vertical {80,80,38,105,68,0}, then the sweep to 0 degrees.
  const bool zero = collect_until(sim, samples, [](const PulseSample& p) {
    for (const auto& v : p.us) if (!v || std::abs(*v - 544) > 3) return false;
    return true;
  }, 10s);
  EXPECT_TRUE(zero) << "the thesis controller sweeps to 0 deg at boot";
  auto cli = std::async(std::launch::async, [&] {
    return run_command("move --robot legacy:" + pty + " --servo-deg 100 80 60 120 30 10");
  });
  bool saw_vertical = false;
  for (const auto& p : samples)
    if (p.us[3] && std::abs(*p.us[3] - thesis_pulse_for_deg(105)) <= 3) saw_vertical = true;
  EXPECT_TRUE(saw_vertical);
  const bool arrived = collect_until(sim, samples, [&](const PulseSample& p) {
    for (std::size_t i = 0; i < 6; ++i) if (!p.us[i] || std::abs(*p.us[i] - thesis_pulse_for_deg(deg[i])) > 3) return false;
    return true;
  }, 15s);
  const auto r = cli.get();
  EXPECT_EQ(r.exit_code, 0) << r.err << r.out;
  EXPECT_NE(r.out.find("thesis protocol"), std::string::npos) << r.out;
  ASSERT_TRUE(arrived);
  // And it stays there.
  samples.clear();
  collect_until(sim, samples, [](const PulseSample&) { return false; }, 500ms);
  for (const auto& p : samples)
    for (std::size_t i = 0; i < 6; ++i) EXPECT_NEAR(p.us[i].value_or(-1), thesis_pulse_for_deg(deg[i]), 3) << "servo " << i;
}

TEST(LinkCli, MoveLegacyCopesWithTheSingleResendRequest) {
  AvrsimProcess sim(TELEARM_AVRSIM_EXE, {"--elf", THESIS_FIRMWARE_ELF, "--speed", "1", "--report-hz", "50"});
  const std::string pty = start_sim(sim);
  std::vector<PulseSample> samples;
  ASSERT_TRUE(collect_until(sim, samples, [](const PulseSample& p) {
    for (const auto& v : p.us) if (!v || std::abs(*v - 544) > 3) return false;
    return true;
  }, 10s));
  {
    // Line noise ahead of the packet: the controller reads it first and asks once for a resend.
    PtyClient noise(pty);
    noise.write_all({0x00});
  }
  auto cli = std::async(std::launch::async, [&] {
    return run_command("move --robot legacy:" + pty + " --servo-deg 10 20 30 40 50 170 --json");
  });
  const int deg[6] = {10, 20, 30, 40, 50, 170};
  const bool arrived = collect_until(sim, samples, [&](const PulseSample& p) {
    for (std::size_t i = 0; i < 6; ++i) if (!p.us[i] || std::abs(*p.us[i] - thesis_pulse_for_deg(deg[i])) > 3) return false;
    return true;
  }, 15s);
  const auto r = cli.get();
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["resend_requested"].get<bool>()) << r.out;
  EXPECT_EQ(j["clamped_mask"].get<int>(), 0) << r.out;
  EXPECT_TRUE(arrived);
}

TEST(LinkCli, MoveDegGoesThroughTheThesisCalibration) {
  // Thesis default (vertical pose: servo 80, 80, 38, 105, 68 at q = 0, 90, 0, 90, 0 deg):
  // servo = offset + q, offsets 80, -10, 38, 15, 68; the gripper keeps --gripper-servo-deg.
  const auto r = run_command("move --robot avrsim --deg 20 80 10 90 0 --gripper-servo-deg 30 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  const std::vector<double> expected = {100, 70, 48, 105, 68, 30};
  for (size_t i = 0; i < 6; ++i) {
    EXPECT_NEAR(j["servo_deg"][i].get<double>(), expected[i], 1e-9) << i;
    EXPECT_NEAR(j["pulse_us"][i].get<double>(), std::lround(544 + expected[i] * 1856 / 180.0), 0.5) << i;
  }
  EXPECT_TRUE(j["verified"].get<bool>());
}

}  // namespace
}  // namespace telearm::test
