// `telearm script --model FILE.urdf` as a real subprocess on the sim backend: a URDF-derived
// arm (generic calibration, numeric IK) takes joint targets and tool poses like the thesis arm.
#include "run_command.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/urdf_import.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <filesystem>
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

}  // namespace
