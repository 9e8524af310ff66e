// `telearm script --model FILE.urdf` as a real subprocess on the sim backend: a URDF-derived
// arm (generic calibration, numeric IK) takes joint targets and tool poses like the thesis arm;
// the shipped SO-101 (built-in `so101`, unedited) in script, calibrate and run.
#include "process_helpers.hpp"
#include "run_command.hpp"

#include "telearm/model/builtin_models.hpp"
#include "telearm/model/model_file.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/urdf_import.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

using nlohmann::json;
using telearm::testing::run_command;

namespace {

constexpr double kDeg = M_PI / 180;

TEST(StationUrdfCli, ScriptDrivesTheSo101ClassArm) {
  const std::string urdf = std::string(TELEARM_TEST_DATA_DIR) + "/so101_class.urdf";
  const std::string db = (std::filesystem::temp_directory_path() / (std::string("telearm_urdf_cli_").append(std::to_string(::getpid())).append(".sqlite"))).string();
  // A tool pose the arm reaches: the FK of a configuration inside the generic calibration's range.
  const telearm::RobotModel m = telearm::load_urdf_model(urdf);
  const std::vector<double> q = {-10 * kDeg, 20 * kDeg, 30 * kDeg, 25 * kDeg, 0};
  const Eigen::Isometry3d T = telearm::tool_pose(m, std::span<const double>(q.data(), q.size()));
  const telearm::ZyxAngles a = telearm::zyx_from_rotation(T.linear());
  const json pose = {{"type", "tool_pose"},
                     {"position_mm", {T.translation().x(), T.translation().y(), T.translation().z()}},
                     {"zyx_deg", {a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg}}};
  const std::string script =
      "{\"type\":\"arm\"}\n"
      "{\"type\":\"joint_target\",\"deg\":[15,25,35,-20,10]}\n"
      "{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":6}\n"
      "{\"type\":\"mode\",\"mode\":\"inverse\"}\n" +
      pose.dump() + "\n" +
      "{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":6}\n"
      "{\"type\":\"wait\",\"s\":0.2}\n";
  const auto r = run_command("script --robot sim --state-hz 20 --model " + urdf + " --db " + db, script);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  std::vector<json> replies, states;
  std::istringstream in(r.out);
  std::string line;
  while (std::getline(in, line)) {
    const json j = json::parse(line);
    (j["type"] == "state" ? states : replies).push_back(j);
  }
  ASSERT_EQ(replies.size(), 7u) << r.out;
  for (const json& rep : replies) EXPECT_TRUE(rep["ok"].get<bool>()) << rep.dump();
  ASSERT_FALSE(states.empty());
  const json& last = states.back();
  // Five joints: the IK takes position + approach, so the roll about the approach axis stays
  // where the joint target left it; compare the tool point, commanded and measured.
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(last["tool"]["position_mm"][static_cast<size_t>(i)].get<double>(), T.translation()[i], 0.5) << last["tool"].dump();
    EXPECT_NEAR(last["tool_measured"]["position_mm"][static_cast<size_t>(i)].get<double>(), T.translation()[i], 2.0) << last["tool_measured"].dump();
  }
  EXPECT_EQ(last["reachability"], "exact");
  std::filesystem::remove(db);
}

std::vector<json> json_lines(const std::string& out) {
  std::vector<json> v;
  std::istringstream in(out);
  std::string line;
  while (std::getline(in, line))
    if (!line.empty()) v.push_back(json::parse(line));
  return v;
}

std::filesystem::path temp_dir(const std::string& tag) {
  const auto d = std::filesystem::temp_directory_path() / ("telearm_so101_" + tag + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

// script --model so101 (and the file by path with --tip): arm, a joint target, inverse mode to
// a reachable pose, the gripper open; the jaw reaches the URDF's upper limit.
// Without --robot, `run` puts the built-in so101 on its bus servos emulated by telearm-bussim
// (every other model on the firmware in simavr; `script` stays on sim). The backend is named on
// the line after the link.
TEST(StationUrdfCli, RunPutsTheShippedSo101OnEmulatedBusServosByDefault) {
  using namespace std::chrono_literals;
  const auto dir = temp_dir("so101_default_robot");
  telearm::testing::Background run("env XDG_DATA_HOME=" + dir.string() + " " + TELEARM_CLI + " run --model so101 --port 0 --db " +
                                       (dir / "r.sqlite").string() + " --web-dir " + (dir / "noweb").string(),
                                   (dir / "err").string());
  const std::string link = run.read_line(60s);
  ASSERT_EQ(link.rfind("http://127.0.0.1:", 0), 0u) << "no link; stderr: " << telearm::testing::slurp(dir / "err");
  const std::string about = run.read_line(10s);
  EXPECT_NE(about.find(" on bussim /dev/pts/"), std::string::npos) << about;
  EXPECT_EQ(run.stop(), 0) << telearm::testing::slurp(dir / "err");
  std::filesystem::remove_all(dir);
}

TEST(StationUrdfCli, ScriptDrivesTheShippedSo101) {
  const auto dir = temp_dir("script");
  const telearm::RobotModel m = telearm::load_model("so101");
  const std::vector<double> q = {15 * kDeg, -25 * kDeg, 35 * kDeg, 30 * kDeg, 5 * kDeg};
  const Eigen::Isometry3d T = telearm::tool_pose(m, std::span<const double>(q.data(), q.size()));
  const telearm::ZyxAngles a = telearm::zyx_from_rotation(T.linear());
  const json pose = {{"type", "tool_pose"},
                     {"position_mm", {T.translation().x(), T.translation().y(), T.translation().z()}},
                     {"zyx_deg", {a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg}}};
  const std::string script =
      "{\"type\":\"arm\"}\n"
      "{\"type\":\"joint_target\",\"deg\":[-10,10,20,-15,0]}\n"
      "{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":6}\n"
      "{\"type\":\"mode\",\"mode\":\"inverse\"}\n" +
      pose.dump() + "\n" +
      "{\"type\":\"gripper\",\"open\":1}\n"
      "{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":6}\n"
      "{\"type\":\"wait\",\"s\":1.0}\n";
  for (const std::string& model : {std::string("so101"), telearm::builtin_model_urdf_path("so101") + " --tip gripper_frame_link"}) {
    const auto r = run_command("script --robot sim --state-hz 0 --model " + model + " --db " + (dir / "r.sqlite").string(), script);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    std::vector<json> replies, states;
    for (const json& j : json_lines(r.out)) (j["type"] == "state" ? states : replies).push_back(j);
    ASSERT_EQ(replies.size(), 8u) << r.out;
    for (const json& rep : replies) EXPECT_TRUE(rep["ok"].get<bool>()) << rep.dump();
    ASSERT_FALSE(states.empty());
    const json& last = states.back();
    ASSERT_EQ(last["q_commanded_deg"].size(), 5u);
    for (int i = 0; i < 3; ++i)
      EXPECT_NEAR(last["tool_measured"]["position_mm"][static_cast<size_t>(i)].get<double>(), T.translation()[i], 3.0) << last["tool_measured"].dump();
    EXPECT_EQ(last["reachability"], "exact");
    ASSERT_TRUE(last.contains("gripper_joint")) << last.dump();
    EXPECT_EQ(last["gripper_joint"]["name"], "gripper");
    EXPECT_NEAR(last["gripper_joint"]["measured_deg"].get<double>(), 1.74533 / kDeg, 1.5) << "open = the URDF's upper limit";
  }
  std::filesystem::remove_all(dir);
}

// calibrate --model so101: jog a joint, record a reference, save; the file is for that model.
TEST(StationUrdfCli, CalibrateTheShippedSo101) {
  const auto dir = temp_dir("calibrate");
  const std::string env = "XDG_DATA_HOME=" + (dir / "xdg").string() + " ";
  const auto r = telearm::testing::run_command_env(env, std::string(TELEARM_CLI) + " calibrate --robot sim --model so101",
                                                   "joint 1\ngoto 10\nref 10\nsave\n");
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("so101_new_calib"), std::string::npos) << r.out;
  std::ifstream in(dir / "xdg" / "telearm" / "calibration-so101_new_calib.json");
  ASSERT_TRUE(in) << r.out << r.err;
  const json cal = json::parse(in);
  ASSERT_EQ(cal["joints"].size(), 5u);
  EXPECT_EQ(cal["gripper_channel"], 5) << "five joints, the gripper servo on channel 5";
  EXPECT_NEAR(cal["joints"][1]["offset_servo_deg"].get<double>(), 90, 0.2) << "servo 100 deg read as 10 deg";
  const auto bad = telearm::testing::run_command_env(env, std::string(TELEARM_CLI) + " calibrate --robot sim --model so101 --tip nope", "quit\n");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("gripper_frame_link"), std::string::npos) << bad.err;
  std::filesystem::remove_all(dir);
}

// A plain HTTP/1.0 GET on 127.0.0.1: the status code and the body.
std::pair<int, std::string> http_get(unsigned short port, const std::string& target) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return {-1, ""};
  }
  const std::string req = "GET " + target + " HTTP/1.0\r\nHost: 127.0.0.1:" + std::to_string(port) + "\r\n\r\n";
  (void)!::write(fd, req.data(), req.size());
  std::string resp;
  char buf[65536];
  for (ssize_t n; (n = ::read(fd, buf, sizeof buf)) > 0;) resp.append(buf, static_cast<size_t>(n));
  ::close(fd);
  const size_t sp = resp.find(' '), body = resp.find("\r\n\r\n");
  if (sp == std::string::npos || body == std::string::npos) return {-1, resp};
  return {std::stoi(resp.substr(sp + 1, 3)), resp.substr(body + 4)};
}

// run --model so101: the station starts and serves the URDF's meshes from models/so101 under
// /meshes/ (the welcome's mesh_url values), byte for byte.
TEST(StationUrdfCli, RunServesTheShippedSo101Meshes) {
  const auto dir = temp_dir("run");
  int out[2];
  ASSERT_EQ(pipe(out), 0);
  const std::string cmd = std::string("exec ") + TELEARM_CLI + " run --robot sim --model so101 --port 0 --db " + (dir / "r.sqlite").string() +
                          " --web-dir " + (dir / "noweb").string() + " 2>" + (dir / "err").string();
  const pid_t pid = fork();
  if (pid == 0) {
    dup2(out[1], STDOUT_FILENO);
    close(out[0]);
    setenv("XDG_DATA_HOME", dir.c_str(), 1);
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  close(out[1]);
  // The first line is the link; wait for it with a deadline.
  std::string first;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (first.find('\n') == std::string::npos && std::chrono::steady_clock::now() < deadline) {
    pollfd p{out[0], POLLIN, 0};
    if (poll(&p, 1, 200) <= 0) continue;
    char c[256];
    const ssize_t n = ::read(out[0], c, sizeof c);
    if (n <= 0) break;
    first.append(c, static_cast<size_t>(n));
  }
  const auto colon = first.rfind(':', first.find('/', 7)), slash = first.find('/', 7), eq = first.find("token=");
  const bool linked = colon != std::string::npos && slash != std::string::npos && eq != std::string::npos;
  if (linked) {
    const unsigned short port = static_cast<unsigned short>(std::stoi(first.substr(colon + 1, slash - colon - 1)));
    const std::string token = first.substr(eq + 6, first.find('\n') - eq - 6);
    for (const char* mesh : {"assets/moving_jaw_so101_v1.stl", "assets/base_so101_v2.stl"}) {
      const auto [status, body] = http_get(port, std::string("/meshes/") + mesh + "?token=" + token);
      EXPECT_EQ(status, 200) << mesh;
      const std::string file = telearm::testing::slurp(std::filesystem::path(telearm::builtin_model_urdf_path("so101")).parent_path() / mesh);
      ASSERT_FALSE(file.empty()) << mesh;
      EXPECT_TRUE(body == file) << mesh << ": " << body.size() << " bytes served, " << file.size() << " in the file";
    }
    EXPECT_NE(http_get(port, "/meshes/assets/moving_jaw_so101_v1.stl").first, 200) << "no token, no mesh";
  }
  ::kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
  close(out[0]);
  EXPECT_TRUE(linked) << "telearm run printed no link: '" << first << "'; stderr: " << telearm::testing::slurp(dir / "err");
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "status " << status << "; stderr: " << telearm::testing::slurp(dir / "err");
  std::filesystem::remove_all(dir);
}

}  // namespace
