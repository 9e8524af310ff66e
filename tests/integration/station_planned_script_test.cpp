// Issue 15's acceptance case through `telearm script`, as an automation drives it: the thesis
// arm, a keep-out sphere (r = 50 mm) between two tool poses, and `tool_pose` to the far one in
// the planned mode — on the in-process `sim` and on the real firmware in simavr (`avrsim`). The
// checks are independent of the station: every state line's commanded and measured joints, and
// on avrsim every pulse width simavr measured on the servo pins (through the calibration), are
// checked against the arm's collision geometry by FCL alone, and the far pose must be reached.
#include "run_command.hpp"
#include "thesis_obstacle_case.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/planning/collision_checker.hpp"
#include "telearm/planning/collision_model.hpp"
#include "telearm/station/calibration.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <fmt/format.h>

#include <filesystem>
#include <fstream>
#include <sstream>

using nlohmann::json;
using telearm::testing::run_command;

namespace {
constexpr double kDeg = M_PI / 180;

using Case = telearm::testing::ThesisObstacleCase;

void far_side(const std::string& robot) {
  const Case c;
  const auto dir = std::filesystem::temp_directory_path() / fmt::format("telearm_planned_{}_{}", robot, ::getpid());
  std::filesystem::create_directories(dir);
  const Eigen::Vector3d centre = c.pose(0).translation();
  const std::string script = fmt::format(
      "{{\"type\":\"arm\"}}\n"
      "{{\"type\":\"joint_target\",\"deg\":[-40,40,60,40,0]}}\n"
      "{{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":20}}\n"
      "{{\"type\":\"scene_add\",\"item\":{{\"id\":\"ball\",\"kind\":\"keep_out_sphere\",\"center_mm\":[{},{},{}],\"radius_mm\":50}}}}\n"
      "{{\"type\":\"mode\",\"mode\":\"planned\"}}\n"
      "{{\"type\":\"tool_pose\",{}}}\n"
      "{{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":30}}\n"
      "{{\"type\":\"disarm\"}}\n",
      centre.x(), centre.y(), centre.z(), Case::pose_fields(c.pose(40)));
  const std::string log = (dir / "avrsim.jsonl").string();
  std::string args = fmt::format("script --robot {} --state-hz 50 --db {}", robot, (dir / "rec.sqlite").string());
  if (robot == "avrsim") args += fmt::format(" --avrsim-log {} --avrsim-report-hz 100", log);
  const auto r = run_command(args, script);
  ASSERT_EQ(r.exit_code, 0) << r.err << "\n" << r.out.substr(0, 4000);

  // The independent checker: the same collision model (the engine's capsules), FCL for every pair.
  telearm::planning::CheckerOptions co;
  co.own_capsule_code = false;
  const telearm::RobotModel narrowed = [&] {
    Eigen::VectorXd lo(5), hi(5);
    for (int i = 0; i < 5; ++i) c.calibration.joint_range_rad(i, lo[i], hi[i]);
    return c.model.with_narrowed_limits(lo, hi);
  }();
  const telearm::planning::CollisionChecker checker(telearm::planning::CollisionModel::build(narrowed),
                                                    {{"ball", telearm::planning::SphereObstacle{centre, 50}}}, co);
  telearm::planning::CheckerWorkspace ws(checker);
  // The sphere alone (joint limits are the station's business, and a measured angle may sit a
  // hair beyond one): the distance to it, for commanded, measured and simavr's pulses.
  const auto clearance = [&](const std::vector<double>& q) { return checker.distance(q, ws).distance_mm; };

  std::istringstream out(r.out);
  int states = 0;
  bool planned = false;
  double closest = INFINITY;
  json last;
  for (std::string line; std::getline(out, line);) {
    const json j = json::parse(line, nullptr, false);
    if (j.is_discarded()) continue;
    if (j.value("type", "") == "reply" && j.contains("plan")) planned = true;
    if (j.value("type", "") != "state") continue;
    for (const char* key : {"q_commanded_deg", "q_measured_deg"}) {
      std::vector<double> q;
      for (double d : j[key]) q.push_back(d * kDeg);
      closest = std::min(closest, clearance(q));
    }
    last = j;
    ++states;
  }
  EXPECT_TRUE(planned) << "the tool_pose reply carries its plan";
  EXPECT_GT(states, 50);
  EXPECT_GT(closest, 0) << "a commanded or measured state touched the sphere";
  ASSERT_TRUE(last.is_object());
  const Eigen::Vector3d reached(last["tool"]["position_mm"][0], last["tool"]["position_mm"][1], last["tool"]["position_mm"][2]);
  EXPECT_LT((reached - c.pose(40).translation()).norm(), 1.0) << "the far pose reached";

  if (robot == "avrsim") {
    std::ifstream in(log);
    int samples = 0;
    double closest_pulses = INFINITY;
    for (std::string line; std::getline(in, line);) {
      const std::optional<std::array<double, 5>> q = c.measured_q(json::parse(line, nullptr, false));
      if (!q) continue;
      closest_pulses = std::min(closest_pulses, clearance(std::vector<double>(q->begin(), q->end())));
      ++samples;
    }
    EXPECT_GT(samples, 100) << log;
    // 1 µs of pulse is 0.1 deg of servo: a fraction of a millimetre at this reach.
    EXPECT_GT(closest_pulses, 0) << "the firmware's measured pulses put the arm into the sphere";
    std::printf("planned far side (avrsim): %d states, %d pulse samples, closest %.1f mm (states) / %.1f mm (pulses)\n", states, samples, closest,
                closest_pulses);
  } else {
    std::printf("planned far side (%s): %d states, closest %.1f mm\n", robot.c_str(), states, closest);
  }
  std::filesystem::remove_all(dir);
}

TEST(StationPlannedScript, FarSideOfTheSphereOnTheSim) { far_side("sim"); }
TEST(StationPlannedScript, FarSideOfTheSphereOnTheRealFirmware) { far_side("avrsim"); }

}  // namespace
