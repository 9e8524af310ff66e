// `telearm fk` / `telearm ik`: the JSON contracts of docs/kinematics.md, the batch mode, and the error
// paths, through the real executable.
#include "run_command.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/builtin_models.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <sstream>

namespace telearm {
namespace {

using nlohmann::json;
using testing::run_command;

TEST(FkCli, JsonContract) {
  const auto r = run_command("fk --model thesis-6dof --deg 0 0 0 0 0 0 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_NEAR(j["position_mm"][0].get<double>(), 272.0, 1e-12);
  EXPECT_NEAR(j["position_mm"][2].get<double>(), -128.2, 1e-12);
  ASSERT_EQ(j["zyx_deg"].size(), 3u);
  ASSERT_EQ(j["T"].size(), 4u);
  EXPECT_EQ(j["T"][3], json({0, 0, 0, 1}));
}

TEST(IkCli, AllBranchesReproduceThePoseThroughFk) {
  const auto r = run_command("ik --model thesis-6dof --pose 234.75 174.32 -67.8 33.5 -29 -166.5 --all --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["reachability"], "exact");
  ASSERT_EQ(j["solutions"].size(), 8u);
  const RobotModel m = thesis_6dof_model();
  const Eigen::Matrix3d R = rotation_from_zyx({33.5 * M_PI / 180, -29 * M_PI / 180, -166.5 * M_PI / 180});
  for (const json& s : j["solutions"]) {
    std::vector<double> q;
    for (const json& v : s["deg"]) q.push_back(v.get<double>() * M_PI / 180);
    const Eigen::Isometry3d T = tool_pose(m, q);
    EXPECT_LT((T.translation() - Eigen::Vector3d(234.75, 174.32, -67.8)).norm(), 1e-9);
    EXPECT_LT(rotation_distance_rad(T.linear(), R), 1e-9);
  }
  // Without --all: one solution, the one nearest the seed.
  const auto one = run_command("ik --pose 150 120 80 20 -30 40 --json --seed-deg 40 20 -40 -170 60 -20");
  ASSERT_EQ(one.exit_code, 0) << one.err;
  EXPECT_EQ(json::parse(one.out)["solutions"].size(), 1u);
}

TEST(IkCli, OutOfReachIsClampedAndSaysSo) {
  const auto r = run_command("ik --pose 900 0 0 0 0 0 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["reachability"], "position_clamped");
  EXPECT_NEAR(j["position_residual_mm"].get<double>(), 900 - 400.2, 1e-9);
}

TEST(KinematicsCli, BadArgumentsExitNonZeroWithAMessage) {
  auto r = run_command("fk --model thesis-9dof --deg 0 0 0 0 0 0");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("unknown model 'thesis-9dof'"), std::string::npos) << r.err;
  r = run_command("fk --deg 0 0 0 0 0");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("expected 6 numbers, got 5"), std::string::npos) << r.err;
  r = run_command("fk --deg 0 0 nan 0 0 0");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("finite"), std::string::npos) << r.err;
  r = run_command("fk --deg 0 0 zero 0 0 0");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_FALSE(r.err.empty());
  r = run_command("ik --pose 1 2 3");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("expected 6 numbers, got 3"), std::string::npos) << r.err;
  r = run_command("fk --model /nonexistent/arm.json --deg 0");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("cannot open model file"), std::string::npos) << r.err;
  EXPECT_TRUE(r.out.empty());
}

TEST(KinematicsCli, BatchKeepsGoingPastBadLines) {
  const std::string in =
      "{\"deg\":[0,0,0,0,0,0]}\n"
      "{\"deg\":[0,0,0]}\n"
      "not json\n"
      "{\"deg\":[0,90,0,0,90,0]}\n";
  const auto r = run_command("fk --batch", in);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::istringstream lines(r.out);
  std::vector<json> out;
  for (std::string l; std::getline(lines, l);) out.push_back(json::parse(l));
  ASSERT_EQ(out.size(), 4u);
  EXPECT_NEAR(out[0]["position_mm"][0].get<double>(), 272, 1e-12);
  EXPECT_EQ(out[1]["line"], 2);
  EXPECT_NE(out[1]["error"].get<std::string>().find("array of 6 numbers"), std::string::npos);
  EXPECT_EQ(out[2]["line"], 3);
  EXPECT_NE(out[2]["error"].get<std::string>().find("not valid JSON"), std::string::npos);
  EXPECT_NEAR(out[3]["position_mm"][2].get<double>(), 400.2, 1e-12);

  const std::string ik_in =
      "{\"pose\":[150,120,80,20,-30,40],\"seed_deg\":[0,0,0,0,0,0]}\n"
      "{\"pose\":[150,120,80,20,-30]}\n"
      "{\"pose\":[150,120,80,20,-30,40],\"all\":true}\n"
      "{\"pose\":[150,120,80,20,-30,40],\"seed\":[0,0,0,0,0,0]}\n";
  const auto ik = run_command("ik --batch", ik_in);
  ASSERT_EQ(ik.exit_code, 0) << ik.err;
  std::istringstream ik_lines(ik.out);
  std::vector<json> ik_out;
  for (std::string l; std::getline(ik_lines, l);) ik_out.push_back(json::parse(l));
  ASSERT_EQ(ik_out.size(), 4u);
  EXPECT_EQ(ik_out[0]["solutions"].size(), 1u);
  EXPECT_EQ(ik_out[1]["line"], 2);
  EXPECT_EQ(ik_out[2]["solutions"].size(), 8u);
  // A typo'd key is an error, not silently ignored.
  EXPECT_EQ(ik_out[3]["line"], 4);
  EXPECT_NE(ik_out[3]["error"].get<std::string>().find("unknown key \"seed\""), std::string::npos) << ik_out[3];
}

}  // namespace
}  // namespace telearm
