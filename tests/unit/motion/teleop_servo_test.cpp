// The teleoperation servo step on the thesis arm: limits at every cycle, staleness stop, the
// plane fixture under arbitrary input, the thesis obstacle experiment with every link, and the
// singularity slow-down.
#include "telearm/model/builtin_models.hpp"
#include "telearm/motion/teleop_servo.hpp"
#include "plane_jog.hpp"

#include <gtest/gtest.h>

#include <random>

namespace telearm::motion {
namespace {

constexpr double kDeg = M_PI / 180;
constexpr double kDt = 0.01;  // 100 Hz

Eigen::VectorXd ready_pose() {  // a comfortable, well-conditioned pose of the thesis arm
  Eigen::VectorXd q(5);
  q << 0, 60 * kDeg, -90 * kDeg, -60 * kDeg, 0;
  return q;
}

TEST(TeleopServo, JointTargetWithinVelocityAccelerationAndLimits) {
  const RobotModel m = thesis_5dof_model();
  ServoLimits lim;
  TeleopServo servo(m, lim, ready_pose());
  std::mt19937_64 rng(71);
  std::uniform_real_distribution<double> u(-2.5, 2.5);
  std::array<double, kMaxDof> prev_qd{};
  double t = 0;
  for (int target = 0; target < 10; ++target) {
    OperatorInput in;
    in.kind = InputKind::joint_target;
    for (int i = 0; i < 5; ++i) in.joints[static_cast<size_t>(i)] = u(rng);
    for (int k = 0; k < 400; ++k, t += kDt) {
      in.t_s = t;
      servo.step(in, kDt, t);
      for (int i = 0; i < 5; ++i) {
        const size_t ui = static_cast<size_t>(i);
        const double qd = servo.qd_commanded()[ui];
        ASSERT_LE(std::abs(qd), m.actuated_joint(i).max_velocity * (1 + 1e-9));
        ASSERT_LE(std::abs(qd - prev_qd[ui]), 4.0 * kDt * (1 + 1e-9) + 1e-12) << "target " << target << " step " << k;
        ASSERT_GE(servo.q_commanded()[ui], m.actuated_joint(i).min + lim.joint_margin_rad - 1e-12);
        ASSERT_LE(servo.q_commanded()[ui], m.actuated_joint(i).max - lim.joint_margin_rad + 1e-12);
        prev_qd[ui] = qd;
      }
    }
    for (int i = 0; i < 5; ++i) EXPECT_NEAR(servo.q_commanded()[static_cast<size_t>(i)], in.joints[static_cast<size_t>(i)], 1e-6);
  }
}

TEST(TeleopServo, StaleInputDeceleratesToAStop) {
  const RobotModel m = thesis_5dof_model();
  TeleopServo servo(m, ServoLimits{}, ready_pose());
  OperatorInput jog;
  jog.kind = InputKind::joint_jog;
  jog.joints[0] = 3.0;  // rad/s, above the 120 deg/s limit
  double t = 0;
  for (int k = 0; k < 100; ++k, t += kDt) {
    jog.t_s = t;
    servo.step(jog, kDt, t);
  }
  EXPECT_NEAR(servo.qd_commanded()[0], 120 * kDeg, 1e-9);  // at its limit while fresh
  // The operator's input stops arriving: after 100 ms the servo ramps down and stays still.
  const double last_input = t - kDt;
  StepResult r;
  double stopped_at = -1;
  for (int k = 0; k < 200; ++k, t += kDt) {
    r = servo.step(OperatorInput{}, kDt, t);
    if (t - last_input < 0.1 - 1e-6) {
      ASSERT_NEAR(servo.qd_commanded()[0], 120 * kDeg, 1e-9) << "slowed before the input was stale";
    } else if (t - last_input > 0.1 + 1e-6) {
      ASSERT_EQ(r.status, StepStatus::stale_stopping);
    }
    if (stopped_at < 0 && servo.qd_commanded()[0] == 0) stopped_at = t;
  }
  ASSERT_GT(stopped_at, 0);
  // Deceleration at 4 rad/s^2 from 2.09 rad/s takes about 0.52 s after going stale.
  EXPECT_LT(stopped_at - last_input, 0.1 + 120 * kDeg / 4.0 + 3 * kDt);
  EXPECT_EQ(servo.qd_commanded()[0], 0.0);
}

TEST(TeleopServo, PlaneFixtureHoldsUnderArbitraryInput) {
  const RobotModel m = thesis_6dof_model();
  Eigen::VectorXd q0(6);
  q0 << 0.2, 60 * kDeg, -90 * kDeg, 0.1, -60 * kDeg, 0;
  TeleopServo servo(m, ServoLimits{}, q0);
  const Eigen::Vector3d normal = Eigen::Vector3d(0.3, -0.2, 1).normalized();
  const test::PlaneJogResult r = test::jog_in_plane(servo, normal, 72, 3000, kDt, 80, 0.3);
  ASSERT_LT(r.worst_off_plane_mm, 1e-6) << "step " << r.worst_step;
  EXPECT_GT(r.moved, 1000);  // it did move (in the plane)
}

// Thesis experiment 4.2: an operator path straight through a keep-out sphere. The tool and
// every link (capsules) stay outside, joint steps stay within limits, and the arm gets past.
TEST(TeleopServo, ObstacleExperimentToolAndLinksStayOutside) {
  const RobotModel m = thesis_5dof_model();
  ServoLimits lim;
  TeleopServo servo(m, lim, ready_pose());
  const Eigen::Isometry3d start = servo.T_base_tool_commanded();
  // Sphere of radius 30 mm centred 80 mm to the side of the tool, on the operator's path.
  const Eigen::Vector3d side(0, 1, 0);
  const KeepOutSphere sphere{start.translation() + 80 * side, 30};
  servo.set_fixtures({sphere});
  double t = 0;
  double min_tool = INFINITY, min_link = INFINITY;
  for (int k = 0; k < 1500; ++k, t += kDt) {
    OperatorInput in;
    in.t_s = t;
    in.kind = InputKind::tool_pose;
    in.T_base_tool = start;
    in.T_base_tool.translation() += std::min(1.0, k / 1000.0) * (160 * side - Eigen::Vector3d(0, 0, 40));  // through it
    servo.step(in, kDt, t);
    const FkWorkspace& fk = servo.frames();
    min_tool = std::min(min_tool, (fk.T_base_tool.translation() - sphere.center).norm() - sphere.radius);
    for (size_t i = 1; i + 1 < fk.T_base_link.size(); ++i)
      min_link = std::min(min_link, capsule_sphere_clearance(fk.T_base_link[i].translation(), fk.T_base_link[i + 1].translation(), lim.link_radius_mm, sphere));
    min_link = std::min(min_link, capsule_sphere_clearance(fk.T_base_link.back().translation(), fk.T_base_tool.translation(), lim.link_radius_mm, sphere));
    for (int i = 0; i < 5; ++i) ASSERT_LE(std::abs(servo.qd_commanded()[static_cast<size_t>(i)]), m.actuated_joint(i).max_velocity * (1 + 1e-9));
  }
  EXPECT_GE(min_tool, -1e-6);
  EXPECT_GE(min_link, -1e-6);
  // The operator's target is beyond the sphere: the arm followed up to it, then slid or stopped
  // at it (here the wrist-to-tool link meets it first and the arm stops), never through it.
  const double progress = (servo.T_base_tool_commanded().translation() - start.translation()).dot(side);
  EXPECT_GT(progress, 20);
}

TEST(TeleopServo, SlowsAndStopsApproachingASingularityButMayLeaveIt) {
  const RobotModel m = thesis_5dof_model();
  ServoLimits lim;
  TeleopServo servo(m, lim, ready_pose());
  // The operator pushes the tool straight out, toward the stretched-elbow singularity.
  const Eigen::Vector3d out = Eigen::Vector3d(servo.T_base_tool_commanded().translation().x(), 0, 0).normalized();
  OperatorInput push;
  push.kind = InputKind::tool_twist;
  push.linear_mm_s = 60 * out;
  double t = 0;
  double min_w = INFINITY;
  bool slowed = false, stopped = false;
  for (int k = 0; k < 1500; ++k, t += kDt) {
    push.t_s = t;
    const StepResult r = servo.step(push, kDt, t);
    slowed |= r.status == StepStatus::singularity_slowed;
    stopped |= r.status == StepStatus::singularity_stopped;
    min_w = std::min(min_w, r.manipulability);
  }
  EXPECT_TRUE(slowed);
  EXPECT_TRUE(stopped);
  EXPECT_GE(min_w, lim.stop_below * 0.5);
  EXPECT_LT(servo.q_commanded()[2], -1e-3);  // the elbow never got straight
  // Pulling back is allowed at once.
  const double x = servo.T_base_tool_commanded().translation().dot(out);
  push.linear_mm_s = -60 * out;
  for (int k = 0; k < 200; ++k, t += kDt) {
    push.t_s = t;
    servo.step(push, kDt, t);
  }
  EXPECT_LT(servo.T_base_tool_commanded().translation().dot(out), x - 5);
}

TEST(TeleopServo, AbsoluteTargetsCompleteWithoutStreaming) {
  // A joint target sent once is a goal: the servo reaches it although no input follows, while
  // a jog sent once stops after the staleness timeout.
  const RobotModel m = thesis_5dof_model();
  TeleopServo servo(m, ServoLimits{}, ready_pose());
  OperatorInput target;
  target.kind = InputKind::joint_target;
  for (int i = 0; i < m.dof(); ++i) target.joints[static_cast<size_t>(i)] = ready_pose()[i];
  target.joints[0] += 0.8;
  double t = 0;
  servo.step(target, kDt, t);
  for (int k = 0; k < 300; ++k) servo.step(OperatorInput{}, kDt, t += kDt);
  EXPECT_NEAR(servo.q_commanded()[0], target.joints[0], 1e-9);

  OperatorInput jog;
  jog.kind = InputKind::joint_jog;
  jog.joints[0] = -0.5;
  jog.t_s = t;
  const double q_before = servo.q_commanded()[0];
  servo.step(jog, kDt, t);
  for (int k = 0; k < 300; ++k) servo.step(OperatorInput{}, kDt, t += kDt);
  const double moved = q_before - servo.q_commanded()[0];
  EXPECT_GT(moved, 0.0);
  EXPECT_LT(moved, 0.5 * (0.1 + 0.5 / 4.0) + 0.01);  // at most ~(stale time + braking) of motion
}

}  // namespace
}  // namespace telearm::motion
