// Trajectories for the teleoperation engine: joint-space point-to-point moves under velocity
// and acceleration limits (trapezoidal or quintic, every joint synchronised to the slowest),
// task-space straight lines with quaternion SLERP, and SQUAD for smooth orientation through
// several waypoints (the thesis's future work, docs/thesis.md §6). Times in s, angles in rad, lengths mm.
#pragma once

#include <Eigen/Geometry>

#include <vector>

namespace telearm::motion {

/// One scalar move of `distance` (>= 0) from rest to rest, time-optimal under |v| <= v_max and
/// |a| <= a_max: accelerate, cruise, decelerate (or a triangle when the cruise speed is never
/// reached). `stretch_to` slows it to a longer duration with the same shape ratios.
class TrapezoidProfile {
 public:
  TrapezoidProfile() = default;
  /// Throws std::invalid_argument for a negative or non-finite distance or non-positive limits.
  TrapezoidProfile(double distance, double v_max, double a_max);
  double duration() const noexcept { return duration_; }
  /// Same distance in a longer time `duration` (>= duration()): lower cruise speed and
  /// acceleration, so both limits still hold.
  void stretch_to(double duration);
  /// A profile of `duration` whose acceleration and deceleration phases each take
  /// `accel_fraction` (in (0, 1/2]) of it.
  static TrapezoidProfile with_shape(double distance, double duration, double accel_fraction);
  /// Position along the move in [0, distance], velocity and acceleration at time t (clamped to
  /// [0, duration]).
  void sample(double t, double& s, double& v, double& a) const noexcept;
  double peak_velocity() const noexcept { return v_; }
  double peak_acceleration() const noexcept { return a_; }

 private:
  double distance_ = 0, v_ = 0, a_ = 0, t_acc_ = 0, duration_ = 0;
};

enum class Profile { trapezoidal, quintic };

/// Rest-to-rest joint move q0 -> q1; each joint's profile is stretched to the slowest joint's
/// duration so they start and arrive together (a straight line in joint space).
class JointMove {
 public:
  /// Throws std::invalid_argument when sizes differ, a value is not finite or a limit is <= 0.
  JointMove(const Eigen::VectorXd& q0, const Eigen::VectorXd& q1, const Eigen::VectorXd& v_max,
            const Eigen::VectorXd& a_max, Profile profile = Profile::trapezoidal);
  double duration() const noexcept { return duration_; }
  /// q, qd, qdd must be sized dof (they are written, never resized).
  void sample(double t, Eigen::VectorXd& q, Eigen::VectorXd& qd, Eigen::VectorXd& qdd) const noexcept;

 private:
  Eigen::VectorXd q0_, delta_;
  Profile profile_;
  double duration_ = 0;
  TrapezoidProfile shape_;  // trapezoidal: the normalised path s(t) in [0, 1]
};

/// Straight tool line P0 -> P1 with orientation by SLERP, both on one trapezoidal path
/// parameter so linear speed <= v_max_mm_s, angular speed <= w_max_rad_s, and the matching
/// accelerations hold along the whole line.
class TaskLine {
 public:
  TaskLine(const Eigen::Isometry3d& T_start, const Eigen::Isometry3d& T_end, double v_max_mm_s, double a_max_mm_s2,
           double w_max_rad_s, double alpha_max_rad_s2);
  double duration() const noexcept { return profile_.duration(); }
  Eigen::Isometry3d sample(double t) const noexcept;
  /// The path parameter u(t) in [0, 1] (position p0 + u (p1 - p0), orientation SLERP at u), for
  /// callers that blend the orientation across lines themselves (SQUAD through waypoints).
  double progress(double t) const noexcept;

 private:
  Eigen::Vector3d p0_, p1_;
  Eigen::Quaterniond q0_, q1_;
  double length_mm_ = 0, angle_rad_ = 0;
  TrapezoidProfile profile_;  // over the normalised parameter u in [0, 1]
};

/// Smooth orientation through waypoints (Shoemake's SQUAD): passes every waypoint exactly,
/// with a continuous angular velocity at the interior ones (SLERP alone has a kink there).
/// Segment i runs for u in [i, i + 1].
class SquadPath {
 public:
  /// At least two waypoints; neighbours are sign-aligned (q and -q are one rotation).
  explicit SquadPath(std::vector<Eigen::Quaterniond> waypoints);
  int segments() const noexcept { return static_cast<int>(q_.size()) - 1; }
  /// u in [0, segments()] (clamped).
  Eigen::Quaterniond sample(double u) const noexcept;

 private:
  std::vector<Eigen::Quaterniond> q_, s_;  // waypoints and their inner control points
};

}  // namespace telearm::motion
