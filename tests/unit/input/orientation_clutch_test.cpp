// The orientation devices' reference frames and the tilt mapping (clutch.hpp; docs/input-imu.md
// "Reference frames", docs/input.md "The tilt mapping"). Every case starts from the physical
// motion in the robot's base frame (x forward from the robot, y left, z up): an earth frame placed
// in the base (NED for the MinIMU-9 firmware, z-up for the phone and quaternion senders), the
// device's body axes placed in the base, and from those what the device would report
// (q = M_base_earth^T · B_base_body). The clutch's result is then compared with the physical
// motion, never with its own formula.
#include "telearm/input/clutch.hpp"
#include "telearm/input/imu_lines.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace telearm::input {
namespace {

constexpr double kDeg = M_PI / 180;

Eigen::Matrix3d Rx(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitX()).toRotationMatrix(); }
Eigen::Matrix3d Ry(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitY()).toRotationMatrix(); }
Eigen::Matrix3d Rz(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }
Eigen::Matrix3d cols(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  Eigen::Matrix3d m;
  m << a, b, c;
  return m;
}

// The earth frames in the base, north (or the z-up frame's x) at `phi` counter-clockwise from the
// base's +x. NED: x north, y east (clockwise from north seen from above), z down.
Eigen::Matrix3d ned_in_base(double phi) {
  return cols({std::cos(phi), std::sin(phi), 0}, {std::sin(phi), -std::cos(phi), 0}, {0, 0, -1});
}
Eigen::Matrix3d zup_in_base(double phi) { return cols({std::cos(phi), std::sin(phi), 0}, {-std::sin(phi), std::cos(phi), 0}, {0, 0, 1}); }
// Level device bodies facing base angle `beta`: the MinIMU-9's forward-right-down, a z-up
// sender's forward-left-up.
Eigen::Matrix3d minimu_body(double beta) {
  return cols({std::cos(beta), std::sin(beta), 0}, {std::sin(beta), -std::cos(beta), 0}, {0, 0, -1});
}
Eigen::Matrix3d zup_body(double beta) { return cols({std::cos(beta), std::sin(beta), 0}, {-std::sin(beta), std::cos(beta), 0}, {0, 0, 1}); }

Eigen::Quaterniond reported(const Eigen::Matrix3d& M_base_earth, const Eigen::Matrix3d& B_base_body) {
  return Eigen::Quaterniond(Eigen::Matrix3d(M_base_earth.transpose() * B_base_body));
}

Eigen::Isometry3d some_tool_pose() {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 2, 3).normalized()) * Eigen::AngleAxisd(2.0, Eigen::Vector3d::UnitY())).toRotationMatrix();
  T.translation() = Eigen::Vector3d(180, -20, 120);
  return T;
}

double angle_between(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) { return Eigen::AngleAxisd(a * b.transpose()).angle(); }

// The firmware's Euler_angles() on a reported rotation (docs/input-imu.md): yaw, pitch.
double firmware_yaw(const Eigen::Quaterniond& q) {
  const Eigen::Matrix3d d = q.toRotationMatrix();
  return std::atan2(d(1, 0), d(0, 0));
}
double firmware_pitch(const Eigen::Quaterniond& q) { return -std::asin(q.toRotationMatrix()(2, 0)); }

TEST(OrientationFrame, NedDeviceYawedClockwiseTurnsTheToolClockwiseAboutBaseUp) {
  const double phi = 73 * kDeg;  // wherever north is: the heading at engage removes it
  const Eigen::Matrix3d M = ned_in_base(phi);
  const Eigen::Matrix3d B0 = minimu_body(0);
  const Eigen::Matrix3d Q = Rz(-30 * kDeg);  // clockwise seen from above
  const Eigen::Quaterniond q0 = reported(M, B0), q1 = reported(M, Q * B0);
  // The firmware calls that +30 deg of yaw.
  EXPECT_NEAR(std::remainder(firmware_yaw(q1) - firmware_yaw(q0), 2 * M_PI), 30 * kDeg, 1e-9);

  OrientationClutch c(OrientationFrame::for_preset(FramePreset::ned));
  const Eigen::Isometry3d T0 = some_tool_pose();
  c.engage(q0, T0);
  const Eigen::Isometry3d T = c.target(q1, 1);
  EXPECT_NEAR(angle_between(T.linear(), Q * T0.linear()), 0, 1e-9);
  const Eigen::AngleAxisd turn(T.linear() * T0.linear().transpose());
  EXPECT_NEAR(turn.angle(), 30 * kDeg, 1e-9);
  EXPECT_NEAR(turn.axis().z(), -1, 1e-9);  // clockwise from above: about −z
  EXPECT_NEAR((T.translation() - T0.translation()).norm(), 0, 1e-12);

  // Today's identity frame on the same device mirrors it (the defect this fixes).
  OrientationClutch identity;
  identity.engage(q0, T0);
  EXPECT_GT(angle_between(identity.target(q1, 1).linear(), Q * T0.linear()), 59 * kDeg);
}

// --imu-frame auto (the IMU's default): the preset is what the line format says at engage. The
// same clockwise turn of a MinIMU (its "!ANG:" lines: ned) then turns the tool clockwise; a
// quaternion line says nothing (zup); an explicit preset is kept whatever the lines say.
TEST(OrientationFrame, AutoTakesTheFramesPresetFromTheDevicesFormat) {
  OrientationFrame automatic = OrientationFrame::for_preset(FramePreset::zup);
  automatic.preset_from_device = true;
  automatic.heading_at_engage = false;
  automatic.heading_rad = 12 * kDeg;
  const OrientationFrame from_ang = resolve_frame(automatic, SenderFrame::ned);
  EXPECT_EQ(from_ang.preset, FramePreset::ned);
  EXPECT_EQ((from_ang.up_device - Eigen::Vector3d(0, 0, -1)).norm(), 0);  // the MinIMU body: z down
  EXPECT_FALSE(from_ang.heading_at_engage);
  EXPECT_EQ(from_ang.heading_rad, 12 * kDeg);
  EXPECT_EQ(resolve_frame(automatic, SenderFrame::unknown).preset, FramePreset::zup);
  EXPECT_EQ(resolve_frame(OrientationFrame::for_preset(FramePreset::zup), SenderFrame::ned).preset, FramePreset::zup);
  // What the parser says of each format.
  EXPECT_TRUE(parse_imu_line("!ANG:1.00,2.00,3.00").ned);
  EXPECT_FALSE(parse_imu_line("Q 1 0 0 0").ned);

  const Eigen::Matrix3d M = ned_in_base(41 * kDeg);
  const Eigen::Matrix3d B0 = minimu_body(0), Q = Rz(-30 * kDeg);  // clockwise seen from above
  automatic.heading_at_engage = true;
  OrientationClutch c(resolve_frame(automatic, SenderFrame::ned));
  const Eigen::Isometry3d T0 = some_tool_pose();
  c.engage(reported(M, B0), T0);
  EXPECT_NEAR(angle_between(c.target(reported(M, Q * B0), 1).linear(), Q * T0.linear()), 0, 1e-9);
}

TEST(OrientationFrame, PitchNoseUpTurnsTheToolAlikeForNedAndZupDevices) {
  const double phi_ned = -120 * kDeg, phi_zup = 15 * kDeg;
  const Eigen::Matrix3d Q = Ry(-25 * kDeg);  // the device facing +x, nose up (Ry(+) dips +x toward −z)
  const Eigen::Quaterniond n0 = reported(ned_in_base(phi_ned), minimu_body(0)), n1 = reported(ned_in_base(phi_ned), Q * minimu_body(0));
  const Eigen::Quaterniond z0 = reported(zup_in_base(phi_zup), zup_body(0)), z1 = reported(zup_in_base(phi_zup), Q * zup_body(0));
  EXPECT_NEAR(firmware_pitch(n1), 25 * kDeg, 1e-9);  // the firmware's positive pitch is nose up
  OrientationClutch ned(OrientationFrame::for_preset(FramePreset::ned)), zup(OrientationFrame::for_preset(FramePreset::zup));
  const Eigen::Isometry3d T0 = some_tool_pose();
  ned.engage(n0, T0);
  zup.engage(z0, T0);
  const Eigen::Matrix3d Rn = ned.target(n1, 1).linear(), Rzup = zup.target(z1, 1).linear();
  EXPECT_NEAR(angle_between(Rn, Q * T0.linear()), 0, 1e-9);
  EXPECT_NEAR(angle_between(Rzup, Q * T0.linear()), 0, 1e-9);
  const Eigen::AngleAxisd turn(Rn * T0.linear().transpose());
  EXPECT_NEAR(turn.axis().y(), -1, 1e-9);
  // Scaled: half the angle, same axis.
  EXPECT_NEAR(angle_between(ned.target(n1, 0.5).linear(), Ry(-12.5 * kDeg) * T0.linear()), 0, 1e-9);
}

TEST(OrientationFrame, HeadingAtEngageMakesTheHandsForwardTheBasesX) {
  // The operator faces base +y (the device yawed 90 deg at engage), then rolls the device about
  // its own forward axis: for the operator that is a roll, so the tool rolls about base +x.
  for (const FramePreset p : {FramePreset::ned, FramePreset::zup}) {
    SCOPED_TRACE(to_string(p));
    const double beta = 90 * kDeg;
    const Eigen::Matrix3d M = p == FramePreset::ned ? ned_in_base(31 * kDeg) : zup_in_base(-77 * kDeg);
    const Eigen::Matrix3d B0 = p == FramePreset::ned ? minimu_body(beta) : zup_body(beta);
    const Eigen::Vector3d forward = B0.col(0);  // base +y
    const Eigen::Matrix3d Q = Eigen::AngleAxisd(20 * kDeg, forward).toRotationMatrix();  // right side down
    OrientationClutch c(OrientationFrame::for_preset(p));
    const Eigen::Isometry3d T0 = some_tool_pose();
    c.engage(reported(M, B0), T0);
    const Eigen::AngleAxisd turn(c.target(reported(M, Q * B0), 1).linear() * T0.linear().transpose());
    EXPECT_NEAR(turn.angle(), 20 * kDeg, 1e-9);
    EXPECT_NEAR(turn.axis().x(), 1, 1e-9);
  }
}

TEST(OrientationFrame, FixedHeadingIsTheYawTheDeviceReportsAlongBaseX) {
  // The heading read off the device pointed along the robot's +x: afterwards the device maps
  // one to one, whichever way the operator faces at engage (here 70 deg left of +x).
  const Eigen::Matrix3d M = ned_in_base(40 * kDeg);
  OrientationFrame f = OrientationFrame::for_preset(FramePreset::ned);
  f.heading_at_engage = false;
  f.heading_rad = firmware_yaw(reported(M, minimu_body(0)));
  EXPECT_NEAR(f.heading_rad, 40 * kDeg, 1e-9);  // north is 40 deg left of +x: +x is 40 deg clockwise of north
  const Eigen::Matrix3d B0 = minimu_body(70 * kDeg);
  const Eigen::Matrix3d Q = Eigen::AngleAxisd(15 * kDeg, B0.col(0)).toRotationMatrix() * Rz(10 * kDeg);
  OrientationClutch c(f);
  const Eigen::Isometry3d T0 = some_tool_pose();
  c.engage(reported(M, B0), T0);
  EXPECT_NEAR(angle_between(c.target(reported(M, Q * B0), 1).linear(), Q * T0.linear()), 0, 1e-9);
  // A zup sender's fixed heading is counter-clockwise: its x 25 deg right of the base's +x.
  OrientationFrame g = OrientationFrame::for_preset(FramePreset::zup);
  g.heading_at_engage = false;
  g.heading_rad = 25 * kDeg;
  const Eigen::Matrix3d Mz = zup_in_base(-25 * kDeg);
  OrientationClutch z(g);
  z.engage(reported(Mz, zup_body(-50 * kDeg)), T0);
  const Eigen::Matrix3d Qz = Rx(12 * kDeg) * Ry(-7 * kDeg);
  EXPECT_NEAR(angle_between(z.target(reported(Mz, Qz * zup_body(-50 * kDeg)), 1).linear(), Qz * T0.linear()), 0, 1e-9);
}

TEST(OrientationFrame, HeadingWithForwardNearVerticalFollowsTheUpAxis) {
  // The MinIMU held nose up (forward 85 deg up) facing base angle 60 deg: the heading is still
  // 60 deg (its up axis leans back from there), so a yaw about the vertical stays a yaw.
  const Eigen::Matrix3d M = ned_in_base(0);
  const double beta = 60 * kDeg;
  const Eigen::Matrix3d B0 = Rz(beta) * Ry(-85 * kDeg) * Rz(-beta) * minimu_body(beta);
  const OrientationFrame f = OrientationFrame::for_preset(FramePreset::ned);
  const double a = forward_heading_rad(f, reported(M, B0));
  EXPECT_NEAR(a, beta, 1e-9);
  // Straight up and straight down: the same heading from the up axis.
  EXPECT_NEAR(forward_heading_rad(f, reported(M, Rz(beta) * Ry(-90 * kDeg) * Rz(-beta) * minimu_body(beta))), beta, 1e-9);
  EXPECT_NEAR(forward_heading_rad(f, reported(M, Rz(beta) * Ry(90 * kDeg) * Rz(-beta) * minimu_body(beta))), beta, 1e-9);
  // The phone's forward is its top edge: flat, screen up, top toward base angle beta.
  const Eigen::Matrix3d phone_body = cols({std::sin(beta), -std::cos(beta), 0}, {std::cos(beta), std::sin(beta), 0}, {0, 0, 1});
  EXPECT_NEAR(forward_heading_rad(OrientationFrame::phone(), reported(zup_in_base(0), phone_body)), beta, 1e-9);
}

TEST(TiltVelocity, DeadZoneRampAndSaturation) {
  const TiltOptions o;  // the defaults the checks below are worked out for
  ASSERT_NEAR(o.dead_zone_rad, 5 * kDeg, 1e-12);
  ASSERT_NEAR(o.full_speed_rad, 30 * kDeg, 1e-12);
  ASSERT_EQ(o.base_speed_mm_s, 50);
  EXPECT_EQ(tilt_velocity_mm_s(Ry(4.9 * kDeg), 1), Eigen::Vector3d::Zero());
  EXPECT_EQ(tilt_velocity_mm_s(Ry(-4.9 * kDeg), 1), Eigen::Vector3d::Zero());
  EXPECT_NEAR((tilt_velocity_mm_s(Ry(17.5 * kDeg), 1) - Eigen::Vector3d(25, 0, 0)).norm(), 0, 1e-9);  // half way: half speed
  EXPECT_NEAR((tilt_velocity_mm_s(Ry(30 * kDeg), 1) - Eigen::Vector3d(50, 0, 0)).norm(), 0, 1e-9);
  EXPECT_NEAR((tilt_velocity_mm_s(Ry(60 * kDeg), 1) - Eigen::Vector3d(50, 0, 0)).norm(), 0, 1e-9);  // saturated
  EXPECT_NEAR((tilt_velocity_mm_s(Ry(45 * kDeg), 0.4) - Eigen::Vector3d(20, 0, 0)).norm(), 0, 1e-9);  // the scale's limit
  TiltOptions wide;
  wide.dead_zone_rad = 10 * kDeg;
  wide.full_speed_rad = 20 * kDeg;
  wide.base_speed_mm_s = 100;
  EXPECT_NEAR(tilt_velocity_mm_s(Ry(15 * kDeg), 1, wide).x(), 50, 1e-9);
}

TEST(TiltVelocity, DirectionFollowsTheLeanAndTwistDoesNothing) {
  // Tilt forward (the top leans toward +x: Ry(+)) → +x; tilt left (the left side down: Rx(−)) → +y.
  EXPECT_GT(tilt_velocity_mm_s(Ry(20 * kDeg), 1).x(), 0);
  EXPECT_LT(tilt_velocity_mm_s(Ry(-20 * kDeg), 1).x(), 0);
  const Eigen::Vector3d left = tilt_velocity_mm_s(Rx(-20 * kDeg), 1);
  EXPECT_NEAR(left.y(), 30, 1e-9);
  EXPECT_NEAR(left.x(), 0, 1e-9);
  // A twist about the vertical alone does nothing, and does not change a tilt's direction.
  EXPECT_EQ(tilt_velocity_mm_s(Rz(70 * kDeg), 1), Eigen::Vector3d::Zero());
  EXPECT_NEAR((tilt_velocity_mm_s(Ry(20 * kDeg) * Rz(70 * kDeg), 1) - tilt_velocity_mm_s(Ry(20 * kDeg), 1)).norm(), 0, 1e-9);
  // A lean toward 40 deg: velocity toward 40 deg, the speed of the lean's angle; z never moves.
  const Eigen::Matrix3d lean = Rz(40 * kDeg) * Ry(20 * kDeg) * Rz(-40 * kDeg);
  const Eigen::Vector3d v = tilt_velocity_mm_s(lean, 1);
  EXPECT_NEAR(std::atan2(v.y(), v.x()), 40 * kDeg, 1e-9);
  EXPECT_NEAR(v.norm(), 30, 1e-9);
  EXPECT_EQ(v.z(), 0);
}

TEST(TiltVelocity, ThroughTheClutchTheSameHandMotionMovesAlikeUnderNedAndZup) {
  // The operator faces base angle 130 deg at engage; tilting forward (for the operator) moves
  // the tool along +x, tilting left along +y, for either device.
  const double beta = 130 * kDeg;
  const Eigen::Matrix3d fwd = Rz(beta) * Ry(20 * kDeg) * Rz(-beta), left = Rz(beta) * Rx(-20 * kDeg) * Rz(-beta);
  for (const FramePreset p : {FramePreset::ned, FramePreset::zup}) {
    SCOPED_TRACE(to_string(p));
    const Eigen::Matrix3d M = p == FramePreset::ned ? ned_in_base(-10 * kDeg) : zup_in_base(200 * kDeg);
    const Eigen::Matrix3d B0 = p == FramePreset::ned ? minimu_body(beta) : zup_body(beta);
    OrientationClutch c(OrientationFrame::for_preset(p));
    c.engage(reported(M, B0), some_tool_pose());
    EXPECT_EQ(c.tilt_velocity_mm_s(reported(M, B0), 1), Eigen::Vector3d::Zero());
    EXPECT_NEAR((c.tilt_velocity_mm_s(reported(M, fwd * B0), 1) - Eigen::Vector3d(30, 0, 0)).norm(), 0, 1e-9);
    EXPECT_NEAR((c.tilt_velocity_mm_s(reported(M, left * B0), 1) - Eigen::Vector3d(0, 30, 0)).norm(), 0, 1e-9);
    EXPECT_EQ(c.tilt_velocity_mm_s(reported(M, Rz(45 * kDeg) * B0), 1), Eigen::Vector3d::Zero());
  }
}

}  // namespace
}  // namespace telearm::input
