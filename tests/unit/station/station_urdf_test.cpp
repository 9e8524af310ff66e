// URDF-derived arms in the station: the generic calibration (Calibration::default_for) and the
// Station on the `sim` backend with so101_class.urdf (joint targets, tool poses, the welcome's
// link visuals), and the shipped SO-101 with its jaw as the gripper.
#include "telearm/station/station.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/model/model_file.hpp"
#include "urdf_test_arms.hpp"
#include "telearm/model/urdf_import.hpp"

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <thread>

namespace telearm::station {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;
constexpr double kDeg = M_PI / 180;

std::string data_path(const std::string& file) { return std::string(TELEARM_TEST_DATA_DIR) + "/" + file; }

TEST(CalibrationDefaultFor, ThesisModelsKeepTheThesisDefault) {
  for (const RobotModel& m : {thesis_5dof_model(), thesis_6dof_model()}) {
    const Calibration a = Calibration::default_for(m), b = Calibration::thesis_default(m);
    EXPECT_EQ(a.to_json(), b.to_json()) << m.name();
  }
}

TEST(CalibrationDefaultFor, UrdfArmsGetTheGenericMap) {
  for (const char* file : {"so101_class.urdf", "ur5.urdf"}) {
    const RobotModel m = load_urdf_model(data_path(file));
    const Calibration c = Calibration::default_for(m);
    EXPECT_NO_THROW(c.validate(m));
    ASSERT_EQ(static_cast<int>(c.joints.size()), m.dof());
    EXPECT_EQ(c.gripper_channel, m.dof() < 6 ? m.dof() : -1) << file;
    const Eigen::VectorXd home = m.home();
    for (int i = 0; i < m.dof(); ++i) {
      const JointCalibration& j = c.joints[static_cast<size_t>(i)];
      EXPECT_EQ(j.servo_channel, i);
      EXPECT_EQ(j.sign, 1);
      EXPECT_EQ(j.scale, 1);
      EXPECT_DOUBLE_EQ(c.servo_deg(i, 0), 90) << "q = 0 is servo 90 deg";
      for (double q : {-1.2, -0.3, 0.0, 0.7, 1.5}) EXPECT_NEAR(c.joint_rad(i, c.servo_deg(i, q)), q, 1e-12) << "round trip";
      double lo = 0, hi = 0;
      c.joint_range_rad(i, lo, hi);
      EXPECT_NEAR(lo, -90 * kDeg, 1e-12);
      EXPECT_NEAR(hi, 90 * kDeg, 1e-12);
      EXPECT_GE(home[i], lo) << file << " joint " << i;
      EXPECT_LE(home[i], hi) << file << " joint " << i;
    }
    // The narrowed model the Station runs keeps home inside its limits.
    Eigen::VectorXd lo(m.dof()), hi(m.dof());
    for (int i = 0; i < m.dof(); ++i) c.joint_range_rad(i, lo[i], hi[i]);
    const RobotModel narrowed = m.with_narrowed_limits(lo, hi);
    EXPECT_EQ(narrowed.home(), home) << file;
    // Pulses for home are inside the servo range.
    std::array<double, 6> pulses{};
    EXPECT_TRUE(c.pulses_from_joints(std::span<const double>(home.data(), static_cast<size_t>(home.size())), pulses, 1500));
  }
}

TEST(CalibrationDefaultFor, RefusesChainsWithMoreJointsThanChannels) {
  const RobotModel panda = load_urdf_model(data_path("panda.urdf"));  // 7 joints
  try {
    (void)Calibration::default_for(panda);
    FAIL() << "a 7-joint chain was mapped onto 6 channels";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("7 joints"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("6 servo channels"), std::string::npos) << e.what();
  }
  std::vector<RobotModel::JointSpec> specs(8);
  for (size_t i = 0; i < specs.size(); ++i) {
    specs[i].name = fmt::format("j{}", i);
    specs[i].T_before.translation() = Eigen::Vector3d(0, 0, 50);
  }
  const RobotModel eight = RobotModel::from_joints("eight", specs);
  EXPECT_THROW((void)Calibration::default_for(eight), std::invalid_argument);
}

TEST(CalibrationDefaultFor, RefusesAHomeOutsideTheServoRange) {
  std::vector<RobotModel::JointSpec> specs(4);
  for (size_t i = 0; i < specs.size(); ++i) {
    specs[i].name = fmt::format("j{}", i);
    specs[i].T_before.translation() = Eigen::Vector3d(0, 0, 50);
  }
  specs[2].home = 2.0;  // 115 deg: the servo's 0..180 cannot hold it with q = 0 at 90
  const RobotModel m = RobotModel::from_joints("bent", specs);
  try {
    (void)Calibration::default_for(m);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("j2"), std::string::npos) << e.what();
  }
}

class StationUrdfTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const RobotModel model = load_urdf_model(data_path("so101_class.urdf"));
    StationOptions o;
    station = std::make_unique<Station>(model, Calibration::default_for(model), make_backend("sim", {}), o);
    station->start(5s);
    ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 3s));
  }
  void TearDown() override {
    if (station) station->stop();
  }
  void ok(const json& m) {
    const json r = station->handle(m);
    ASSERT_TRUE(r.value("ok", false)) << m.dump() << " -> " << r.dump();
  }
  void arm() {
    ok({{"type", "arm"}});
    ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::armed; }, 2s));
  }
  std::unique_ptr<Station> station;
};

TEST_F(StationUrdfTest, JointTargetIsMeasured) {
  arm();
  const std::vector<double> q_deg = {20, 30, 40, -25, 15};
  ok({{"type", "joint_target"}, {"deg", q_deg}});
  const bool reached = station->wait_for(
      [&](const StationSnapshot& x) {
        if (!x.measured_valid || x.state == StationState::moving) return false;
        for (size_t i = 0; i < q_deg.size(); ++i)
          if (std::abs(x.q_measured_rad[i] / kDeg - q_deg[i]) > 0.5) return false;
        return true;
      },
      6s);
  EXPECT_TRUE(reached) << station->snapshot().q_measured_rad[0] / kDeg;
}

TEST_F(StationUrdfTest, ToolPoseIsReached) {
  arm();
  ok({{"type", "mode"}, {"mode", "inverse"}});
  const std::array<double, 5> q = {-15 * kDeg, 25 * kDeg, 35 * kDeg, 30 * kDeg, 10 * kDeg};
  const Eigen::Isometry3d T = tool_pose(station->model(), std::span<const double>(q.data(), q.size()));
  const ZyxAngles a = zyx_from_rotation(T.linear());
  const Eigen::Vector3d p = T.translation();
  ok({{"type", "tool_pose"}, {"position_mm", {p.x(), p.y(), p.z()}}, {"zyx_deg", {a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg}}});
  auto tool = [](const Pose3x4& P) { return Eigen::Vector3d(P.m[3], P.m[7], P.m[11]); };
  const bool reached = station->wait_for(
      [&](const StationSnapshot& x) {
        return x.measured_valid && x.state != StationState::moving && (tool(x.T_base_tool_commanded) - p).norm() < 0.5 &&
               (tool(x.T_base_tool_measured) - p).norm() < 3;
      },
      8s);
  const StationSnapshot s = station->snapshot();
  EXPECT_TRUE(reached) << tool(s.T_base_tool_commanded).transpose() << " vs " << p.transpose() << " " << motion::to_string(s.step);
}

TEST_F(StationUrdfTest, WelcomeCarriesTheUrdfVisualsOnStateFrames) {
  const json w = station->welcome();
  const json& visuals = w["model"]["visuals"];
  ASSERT_TRUE(visuals.is_array());
  const RobotModel& m = station->model();
  size_t expected = 0;
  for (const LinkGeometry& g : m.link_geometry()) expected += g.visuals.size();
  ASSERT_GT(expected, 0u);
  EXPECT_EQ(visuals.size(), expected);
  const int frames = station->snapshot().frame_count;
  bool relative_mesh = false, primitive = false;
  for (const json& v : visuals) {
    const int f = v["frame"].get<int>();
    ASSERT_GE(f, 0);
    ASSERT_LT(f, frames - 1) << "a link frame, not the tool";
    ASSERT_EQ(v["T_frame_shape"].size(), 12u);
    const std::string kind = v["kind"];
    if (kind == "mesh") {
      ASSERT_TRUE(v["mesh_url"].is_string()) << v.dump();
      const std::string url = v["mesh_url"];
      EXPECT_EQ(url.rfind("/meshes/", 0), 0u) << url;
      if (v["mesh_path"] == "meshes/gripper.stl") {
        EXPECT_EQ(url, "/meshes/meshes/gripper.stl");
        relative_mesh = true;
      }
    } else {
      primitive = true;
      if (kind == "box") {
        EXPECT_EQ(v["size_mm"].size(), 3u);
      } else {
        EXPECT_GT(v["radius_mm"].get<double>(), 0);
      }
      if (kind == "cylinder") {
        EXPECT_GT(v["length_mm"].get<double>(), 0);
      }
    }
  }
  EXPECT_TRUE(relative_mesh && primitive);
  // The first visual's transform is T_frame_link * T_link_shape of its link, in mm.
  for (const LinkGeometry& g : m.link_geometry()) {
    if (g.visuals.empty()) continue;
    const Eigen::Isometry3d T = g.T_frame_link * g.visuals[0].T_link_shape;
    for (const json& v : visuals) {
      if (v["link"] != g.link_name) continue;
      EXPECT_EQ(v["frame"].get<int>(), g.frame);
      for (int r = 0; r < 3; ++r) EXPECT_NEAR(v["T_frame_shape"][static_cast<size_t>(4 * r + 3)].get<double>(), T.translation()[r], 1e-9);
      break;
    }
    break;
  }
}

// The shipped SO-101 (models/so101, unedited) in the station on `sim`: five arm joints, the jaw
// driven by the gripper command, inverse mode on position + approach.
class StationSo101Test : public ::testing::Test {
 protected:
  void SetUp() override {
    const RobotModel model = load_model("so101");
    station = std::make_unique<Station>(model, Calibration::default_for(model), make_backend("sim", {}), StationOptions{});
    station->start(5s);
    ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 3s));
  }
  void TearDown() override {
    if (station) station->stop();
  }
  void ok(const json& m) {
    const json r = station->handle(m);
    ASSERT_TRUE(r.value("ok", false)) << m.dump() << " -> " << r.dump();
  }
  void arm() {
    ok({{"type", "arm"}});
    ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::armed; }, 2s));
  }
  std::unique_ptr<Station> station;
};

TEST_F(StationSo101Test, WelcomeNamesTheJawAndDrawsItOnTheJaw) {
  const json w = station->welcome();
  const json& m = w["model"];
  EXPECT_EQ(m["dof"], 5);
  EXPECT_EQ(m["joints"].size(), 5u);
  for (const json& j : m["joints"]) EXPECT_NE(j["name"], "gripper") << "the jaw is no arm joint";
  EXPECT_TRUE(m["gripper"].get<bool>());
  const json& g = m["gripper_joint"];
  ASSERT_TRUE(g.is_object()) << m.dump();
  EXPECT_EQ(g["name"], "gripper");
  EXPECT_EQ(g["link"], "moving_jaw_so101_v1_link");
  EXPECT_EQ(g["type"], "revolute");
  EXPECT_NEAR(g["closed_deg"].get<double>(), -0.174533 / kDeg, 1e-9);
  EXPECT_NEAR(g["open_deg"].get<double>(), 1.74533 / kDeg, 1e-9);
  size_t jaw = 0, meshes = 0;
  for (const json& v : m["visuals"]) {
    EXPECT_EQ(v.value("jaw", false), v["link"] == "moving_jaw_so101_v1_link") << v.dump();
    if (v.value("jaw", false)) ++jaw;
    if (v["kind"] == "mesh") {
      ++meshes;
      EXPECT_EQ(v["mesh_url"], "/meshes/" + v["mesh_path"].get<std::string>()) << "relative assets/ paths, served from models/so101";
    }
  }
  EXPECT_EQ(jaw, 1u);
  // Every <visual> of the file is drawn (all are STL meshes), the jaw's included.
  const std::string xml = testing::read_text(builtin_model_urdf_path("so101"));
  size_t in_file = 0;
  for (size_t at = xml.find("<visual>"); at != std::string::npos; at = xml.find("<visual>", at + 1)) ++in_file;
  EXPECT_EQ(meshes, in_file);
  EXPECT_EQ(m["visuals"].size(), in_file);
}

TEST_F(StationSo101Test, GripperCommandMovesTheJawBetweenItsLimits) {
  arm();
  const GripperJoint& g = *station->model().gripper();
  const std::string xml = testing::read_text(builtin_model_urdf_path("so101"));
  const testing::UrdfOracle to_jaw(xml, "", "moving_jaw_so101_v1_link");
  for (const double open : {0.0, 1.0, 0.25}) {
    ok({{"type", "gripper"}, {"open", open}});
    const double want = -0.174533 + open * (1.74533 - -0.174533);  // the URDF's limits
    // The servo gets there (measured through the sim's pulse) and the state says so.
    const bool there = station->wait_for(
        [&](const StationSnapshot& x) { return x.has_jaw && x.measured_valid && std::abs(x.jaw_measured - want) < 0.02; }, 15s);
    const StationSnapshot x = station->snapshot();
    ASSERT_TRUE(there) << "open " << open << ": jaw measured " << x.jaw_measured << " rad, want " << want;
    EXPECT_NEAR(x.jaw_commanded, want, 1e-9);
    const json st = Station::state_to_json(x, station->model());
    ASSERT_TRUE(st.contains("gripper_joint")) << st.dump();
    EXPECT_EQ(st["gripper_joint"]["name"], "gripper");
    EXPECT_NEAR(st["gripper_joint"]["commanded_deg"].get<double>(), want / kDeg, 1e-6);
    EXPECT_NEAR(st["gripper_joint"]["measured_deg"].get<double>(), want / kDeg, 1.5);
    EXPECT_NEAR(st["gripper_open"].get<double>(), open, 1e-12);
    // The jaw frame in the state is urdfdom's jaw link frame at the commanded joints and jaw.
    std::vector<double> q(x.q_commanded_rad.begin(), x.q_commanded_rad.begin() + 5);
    q.push_back(want);
    const Eigen::Isometry3d T = to_jaw.fk(q);
    const json& f = st["gripper_joint"]["frame_commanded"];
    ASSERT_EQ(f.size(), 12u);
    for (int r = 0; r < 3; ++r) {
      EXPECT_NEAR(f[static_cast<size_t>(4 * r + 3)].get<double>(), T.translation()[r], 1e-6);
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(f[static_cast<size_t>(4 * r + c)].get<double>(), T.linear()(r, c), 1e-9);
    }
  }
  EXPECT_DOUBLE_EQ(g.min, -0.174533);
}

TEST_F(StationSo101Test, InverseModeMovesTheToolToAReachablePose) {
  arm();
  ok({{"type", "mode"}, {"mode", "inverse"}});
  const std::array<double, 5> q = {20 * kDeg, -30 * kDeg, 40 * kDeg, 35 * kDeg, 10 * kDeg};
  const Eigen::Isometry3d T = tool_pose(station->model(), std::span<const double>(q.data(), q.size()));
  const ZyxAngles a = zyx_from_rotation(T.linear());
  const Eigen::Vector3d p = T.translation();
  ok({{"type", "tool_pose"}, {"position_mm", {p.x(), p.y(), p.z()}}, {"zyx_deg", {a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg}}});
  auto tool = [](const Pose3x4& P) { return Eigen::Vector3d(P.m[3], P.m[7], P.m[11]); };
  auto approach = [](const Pose3x4& P) { return Eigen::Vector3d(P.m[2], P.m[6], P.m[10]); };
  const bool reached = station->wait_for(
      [&](const StationSnapshot& x) {
        return x.measured_valid && x.state != StationState::moving && (tool(x.T_base_tool_commanded) - p).norm() < 0.5 &&
               (tool(x.T_base_tool_measured) - p).norm() < 3;
      },
      8s);
  const StationSnapshot s = station->snapshot();
  EXPECT_TRUE(reached) << tool(s.T_base_tool_commanded).transpose() << " vs " << p.transpose() << " " << motion::to_string(s.step);
  EXPECT_GT(approach(s.T_base_tool_commanded).dot(T.linear().col(2)), std::cos(1 * kDeg)) << "position + approach";
  EXPECT_EQ(s.reachability, Reachability::exact);
}

// The mesh URL rule on other filename forms (a copy of the arm with its gripper mesh renamed).
std::vector<json> mesh_visuals_for(const std::string& filename) {
  std::string xml;
  {
    std::ifstream in(data_path("so101_class.urdf"));
    std::stringstream ss;
    ss << in.rdbuf();
    xml = ss.str();
  }
  const std::string from = "<mesh filename=\"meshes/gripper.stl\"/>";
  const size_t at = xml.find(from);
  if (at == std::string::npos) throw std::runtime_error("so101_class.urdf changed: no gripper mesh visual");
  xml.replace(at, from.size(), "<mesh filename=\"" + filename + "\" scale=\"0.001 0.001 0.001\"/>");
  const RobotModel model = model_from_urdf_string(xml);
  // The renamed meshes are not files: the visuals only, without collision geometry (which would
  // refuse the missing files).
  StationOptions options;
  options.collision = false;
  Station st(model, Calibration::default_for(model), make_backend("sim", {}), options);
  st.start(5s);
  if (!st.wait_for([](const StationSnapshot& x) { return x.frame_count > 0; }, 3s)) throw std::runtime_error("no state");
  std::vector<json> out;
  const json w = st.welcome();
  for (const json& v : w["model"]["visuals"])
    if (v["kind"] == "mesh") out.push_back(v);
  st.stop();
  return out;
}

TEST(StationWelcome, MeshUrlsMapPackageRootsToTheUrdfDirectory) {
  std::vector<json> v = mesh_visuals_for("package://so101_class/meshes/gripper.stl");
  ASSERT_EQ(v.size(), 1u);
  EXPECT_EQ(v[0]["mesh_url"], "/meshes/meshes/gripper.stl");
  EXPECT_EQ(v[0]["mesh_path"], "package://so101_class/meshes/gripper.stl");
  EXPECT_NEAR(v[0]["scale"][2].get<double>(), 0.001, 1e-15);
  v = mesh_visuals_for("package://other_pkg/gripper.stl");
  EXPECT_EQ(v.at(0)["mesh_url"], "/meshes/gripper.stl");
  for (const char* unserved : {"file:///opt/arm/gripper.stl", "/opt/arm/gripper.stl", "../gripper.stl"}) {
    v = mesh_visuals_for(unserved);
    EXPECT_TRUE(v.at(0)["mesh_url"].is_null()) << unserved << " -> " << v.at(0).dump();
  }
}

TEST(StationWelcome, DhModelsHaveNoVisuals) {
  const RobotModel model = thesis_5dof_model();
  Station st(model, Calibration::default_for(model), make_backend("sim", {}), StationOptions{});
  st.start(5s);
  ASSERT_TRUE(st.wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 3s));
  const json w = st.welcome();
  EXPECT_TRUE(w["model"]["visuals"].is_array());
  EXPECT_TRUE(w["model"]["visuals"].empty());
  st.stop();
}

}  // namespace
}  // namespace telearm::station
