// The teleoperation servo on URDF-derived arms (numeric IK through IkSolver): joint targets,
// tool poses reached, the plane fixture under tool twists, keep-out spheres on every link, and
// no allocation in step() on either IK path.
#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/model/urdf_import.hpp"
#include "telearm/motion/teleop_servo.hpp"

#include <gtest/gtest.h>

#include "allocation_counter.hpp"
#include "plane_jog.hpp"

#include <algorithm>
#include <chrono>
#include <random>
#include <string>

namespace telearm::motion {
namespace {

constexpr double kDeg = M_PI / 180;
constexpr double kDt = 0.01;  // 100 Hz

std::string data_path(const std::string& file) { return std::string(TELEARM_TEST_DATA_DIR) + "/" + file; }

struct Arm {
  const char* file;
  std::vector<double> q0;  // a well-conditioned start inside the limits
};

const std::vector<Arm>& arms() {
  static const std::vector<Arm> a = {
      {"so101_class.urdf", {0.1, 0.4, 0.6, 0.5, 0.1}},
      {"ur5.urdf", {0.2, -1.2, 1.3, -1.5, -1.4, 0.3}},
  };
  return a;
}

Eigen::VectorXd vec(const std::vector<double>& v) { return Eigen::Map<const Eigen::VectorXd>(v.data(), static_cast<Eigen::Index>(v.size())); }

Eigen::Isometry3d fk_tool(const RobotModel& m, const std::vector<double>& q) {
  FkWorkspace ws(m);
  forward_kinematics(m, std::span<const double>(q.data(), q.size()), ws);
  return ws.T_base_tool;
}

// Orientation error as the servo's IK constrains it: the approach (tool z) axis for five
// joints (position + approach mode, roll is not the operator's to choose), the full rotation
// for six or more.
double orientation_error_rad(const RobotModel& m, const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  if (m.dof() == 5) return std::acos(std::clamp(a.linear().col(2).dot(b.linear().col(2)), -1.0, 1.0));
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle();
}

TEST(TeleopServoUrdf, PicksNumericIkForUrdfArmsAndTheClosedFormForTheThesisArm) {
  const RobotModel thesis = thesis_5dof_model();
  Eigen::VectorXd ready(5);
  ready << 0, 60 * kDeg, -90 * kDeg, -60 * kDeg, 0;
  TeleopServo closed(thesis, ServoLimits{}, ready);
  EXPECT_EQ(closed.ik_method(), IkMethod::closed_form);
  for (const Arm& a : arms()) {
    const RobotModel m = load_urdf_model(data_path(a.file));
    TeleopServo servo(m, ServoLimits{}, vec(a.q0));
    EXPECT_EQ(servo.ik_method(), IkMethod::numeric) << a.file;
    EXPECT_NE(servo.ik_description().find(m.dof() == 5 ? "position_approach" : "full_pose"), std::string::npos) << servo.ik_description();
  }
}

TEST(TeleopServoUrdf, JointTargetsAreReachedWithinTheLimits) {
  for (const Arm& a : arms()) {
    const RobotModel m = load_urdf_model(data_path(a.file));
    ServoLimits lim;
    TeleopServo servo(m, lim, vec(a.q0));
    std::mt19937_64 rng(81);
    double t = 0;
    for (int target = 0; target < 4; ++target) {
      OperatorInput in;
      in.kind = InputKind::joint_target;
      for (int i = 0; i < m.dof(); ++i) {
        const Joint& j = m.actuated_joint(i);
        std::uniform_real_distribution<double> u(std::max(j.min, -2.0) + 0.1, std::min(j.max, 2.0) - 0.1);
        in.joints[static_cast<size_t>(i)] = u(rng);
      }
      for (int k = 0; k < 600; ++k, t += kDt) {
        in.t_s = t;
        servo.step(in, kDt, t);
        for (int i = 0; i < m.dof(); ++i) {
          ASSERT_GE(servo.q_commanded()[static_cast<size_t>(i)], servo.lower(i) - 1e-12);
          ASSERT_LE(servo.q_commanded()[static_cast<size_t>(i)], servo.upper(i) + 1e-12);
        }
      }
      for (int i = 0; i < m.dof(); ++i)
        EXPECT_NEAR(servo.q_commanded()[static_cast<size_t>(i)], in.joints[static_cast<size_t>(i)], 1e-6) << a.file << " joint " << i;
    }
  }
}

TEST(TeleopServoUrdf, ToolPosesOfReachableConfigurationsAreReached) {
  for (const Arm& a : arms()) {
    const RobotModel m = load_urdf_model(data_path(a.file));
    TeleopServo servo(m, ServoLimits{}, vec(a.q0));
    std::mt19937_64 rng(82);
    std::uniform_real_distribution<double> d(-0.5, 0.5);
    double t = 0;
    double worst_step_us = 0;
    for (int target = 0; target < 6; ++target) {
      std::vector<double> q = a.q0;  // a configuration near the start, inside the servo's range
      for (int i = 0; i < m.dof(); ++i) q[static_cast<size_t>(i)] = std::clamp(q[static_cast<size_t>(i)] + d(rng), servo.lower(i), servo.upper(i));
      const Eigen::Isometry3d goal = fk_tool(m, q);
      OperatorInput in;
      in.kind = InputKind::tool_pose;
      in.T_base_tool = goal;
      StepResult r;
      for (int k = 0; k < 500; ++k, t += kDt) {
        in.t_s = t;
        const auto t0 = std::chrono::steady_clock::now();
        r = servo.step(in, kDt, t);
        worst_step_us = std::max(worst_step_us, std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count());
      }
      const Eigen::Isometry3d& got = servo.T_base_tool_commanded();
      EXPECT_LT((got.translation() - goal.translation()).norm(), 0.5) << a.file << " target " << target << " " << to_string(r.status);
      EXPECT_LT(orientation_error_rad(m, got, goal), 0.5 * kDeg) << a.file << " target " << target;
      EXPECT_EQ(r.reachability, Reachability::exact) << a.file << " target " << target;
    }
    std::printf("[          ] %s: slowest tool-pose step %.0f us\n", a.file, worst_step_us);
  }
}

TEST(TeleopServoUrdf, UnsolvableToolPoseHolds) {
  const Arm& a = arms()[0];
  const RobotModel m = load_urdf_model(data_path(a.file));
  TeleopServo servo(m, ServoLimits{}, vec(a.q0));
  const Eigen::Isometry3d start = servo.T_base_tool_commanded();
  OperatorInput in;
  in.kind = InputKind::tool_pose;
  in.T_base_tool = start;
  in.T_base_tool.translation() += Eigen::Vector3d(2000, 0, 0);  // far out of reach
  StepResult r;
  for (int k = 0; k < 20; ++k) r = servo.step(in, kDt, k * kDt);
  EXPECT_EQ(r.status, StepStatus::unreachable);
  EXPECT_LT((servo.T_base_tool_commanded().translation() - start.translation()).norm(), 1e-9);
}

// Five joints: a point with an approach the arm cannot take there (the SO-101 class keeps its
// approach in the arm's vertical plane) goes to the point with the nearest orientation, as the
// thesis 5-DOF closed form does.
TEST(TeleopServoUrdf, FiveJointsReachThePointWhenTheApproachIsOutOfReach) {
  const Arm& a = arms()[0];
  const RobotModel m = load_urdf_model(data_path(a.file));
  TeleopServo servo(m, ServoLimits{}, vec(a.q0));
  OperatorInput in;
  in.kind = InputKind::tool_pose;
  in.T_base_tool = servo.T_base_tool_commanded();
  in.T_base_tool.translation() += Eigen::Vector3d(0, 40, 0);  // sideways, same orientation: the pan turns the approach
  StepResult r;
  for (int k = 0; k < 300; ++k) r = servo.step(in, kDt, k * kDt);
  EXPECT_LT((servo.T_base_tool_commanded().translation() - in.T_base_tool.translation()).norm(), 0.5);
  EXPECT_EQ(r.reachability, Reachability::orientation_adjusted);
  EXPECT_GT(r.orientation_residual_rad, 1 * kDeg);
}

TEST(TeleopServoUrdf, PlaneFixtureHoldsUnderToolTwists) {
  for (const Arm& a : arms()) {
    const RobotModel m = load_urdf_model(data_path(a.file));
    TeleopServo servo(m, ServoLimits{}, vec(a.q0));
    const Eigen::Vector3d normal = Eigen::Vector3d(0.3, -0.2, 1).normalized();
    const test::PlaneJogResult r = test::jog_in_plane(servo, normal, 83, 1500, kDt, 40, 0.1);
    // The numeric IK meets its target within 1e-3 mm; the fixture projects every target.
    ASSERT_LT(r.worst_off_plane_mm, 0.01) << a.file << " step " << r.worst_step;
    EXPECT_GT(r.moved, 300) << a.file;  // it did move (in the plane)
  }
}

TEST(TeleopServoUrdf, KeepOutSphereIsNeverEnteredByAnyLink) {
  for (const Arm& a : arms()) {
    const RobotModel m = load_urdf_model(data_path(a.file));
    ServoLimits lim;
    lim.link_radius_mm = 10;
    TeleopServo servo(m, lim, vec(a.q0));
    const Eigen::Isometry3d start = servo.T_base_tool_commanded();
    const Eigen::Vector3d side(0, 1, 0);
    const double reach = m.dof() == 5 ? 60 : 150;  // the small arm gets a small obstacle course
    const KeepOutSphere sphere{start.translation() + reach * side, reach / 3};
    servo.set_fixtures({sphere});
    double t = 0, min_tool = INFINITY, min_link = INFINITY;
    for (int k = 0; k < 1200; ++k, t += kDt) {
      OperatorInput in;
      in.t_s = t;
      in.kind = InputKind::tool_pose;
      in.T_base_tool = start;
      in.T_base_tool.translation() += std::min(1.0, k / 800.0) * (2 * reach * side);  // straight through it
      servo.step(in, kDt, t);
      const FkWorkspace& fk = servo.frames();
      min_tool = std::min(min_tool, (fk.T_base_tool.translation() - sphere.center).norm() - sphere.radius);
      for (size_t i = 1; i + 1 < fk.T_base_link.size(); ++i)
        min_link = std::min(min_link, capsule_sphere_clearance(fk.T_base_link[i].translation(), fk.T_base_link[i + 1].translation(), lim.link_radius_mm, sphere));
      min_link = std::min(min_link, capsule_sphere_clearance(fk.T_base_link.back().translation(), fk.T_base_tool.translation(), lim.link_radius_mm, sphere));
    }
    EXPECT_GE(min_tool, -1e-6) << a.file;
    EXPECT_GE(min_link, -1e-6) << a.file;
    const double progress = (servo.T_base_tool_commanded().translation() - start.translation()).dot(side);
    EXPECT_GT(progress, 5) << a.file << ": it followed the operator up to the sphere";
  }
}

// step() must not allocate, on the closed-form path (thesis arm) and on the numeric path.
long allocations_over_steps(const RobotModel& m, const Eigen::VectorXd& q0) {
  TeleopServo servo(m, ServoLimits{}, q0);
  servo.set_fixtures({KeepOutSphere{Eigen::Vector3d(0, 300, 100), 20}});
  const Eigen::Isometry3d start = servo.T_base_tool_commanded();
  OperatorInput pose, twist, far;
  pose.kind = InputKind::tool_pose;
  pose.T_base_tool = start;
  pose.T_base_tool.translation() += Eigen::Vector3d(5, 5, -5);
  far = pose;
  far.T_base_tool.translation() += Eigen::Vector3d(3000, 0, 0);  // unsolvable: every attempt fails
  twist.kind = InputKind::tool_twist;
  twist.linear_mm_s = Eigen::Vector3d(20, -10, 5);
  twist.angular_rad_s = Eigen::Vector3d(0.05, 0, 0.1);
  double t = 0;
  const long before = testing::allocation_count();
  for (int k = 0; k < 50; ++k, t += kDt) {
    pose.t_s = twist.t_s = far.t_s = t;
    servo.step(k % 3 == 0 ? pose : k % 3 == 1 ? twist : far, kDt, t);
  }
  return testing::allocation_count() - before;
}

TEST(TeleopServoUrdf, StepDoesNotAllocateOnEitherIkPath) {
  Eigen::VectorXd q(5);
  q << 0, 60 * kDeg, -90 * kDeg, -60 * kDeg, 0;
  EXPECT_EQ(allocations_over_steps(thesis_5dof_model(), q), 0) << "closed form";
  for (const Arm& a : arms()) EXPECT_EQ(allocations_over_steps(load_urdf_model(data_path(a.file)), vec(a.q0)), 0) << a.file;
}

}  // namespace
}  // namespace telearm::motion
