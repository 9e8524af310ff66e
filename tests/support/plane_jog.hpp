// Random tool-twist jogging against a TeleopServo whose plane fixture runs through the tool's
// start point: the shared body of the plane-fixture tests (DH arms and URDF arms).
#pragma once

#include "telearm/motion/teleop_servo.hpp"

#include <Eigen/Core>

#include <cmath>
#include <random>

namespace telearm::test {

struct PlaneJogResult {
  double worst_off_plane_mm = 0;  // largest |(p - p0) . normal| over the steps
  int worst_step = -1;
  int moved = 0;                  // steps in which the tool moved more than 1e-3 mm
};

/// `steps` steps of dt_s with normally distributed twists (linear_mm_s and angular_rad_s times
/// a standard normal per component, seeded), also off the plane: the fixture must hold the tool in it.
inline PlaneJogResult jog_in_plane(motion::TeleopServo& servo, const Eigen::Vector3d& normal, unsigned seed, int steps,
                                   double dt_s, double linear_mm_s, double angular_rad_s) {
  using namespace motion;
  const Eigen::Vector3d p0 = servo.T_base_tool_commanded().translation();
  servo.set_fixtures({PlaneFixture{p0, normal}});
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0, 1);
  PlaneJogResult r;
  double t = 0;
  for (int k = 0; k < steps; ++k, t += dt_s) {
    OperatorInput in;
    in.t_s = t;
    in.kind = InputKind::tool_twist;
    in.linear_mm_s = linear_mm_s * Eigen::Vector3d(n(rng), n(rng), n(rng));
    in.angular_rad_s = angular_rad_s * Eigen::Vector3d(n(rng), n(rng), n(rng));
    const Eigen::Vector3d before = servo.T_base_tool_commanded().translation();
    servo.step(in, dt_s, t);
    const Eigen::Vector3d p = servo.T_base_tool_commanded().translation();
    const double off = std::abs((p - p0).dot(normal));
    if (off > r.worst_off_plane_mm) r.worst_off_plane_mm = off, r.worst_step = k;
    r.moved += (p - before).norm() > 1e-3;
  }
  return r;
}

}  // namespace telearm::test
