// Shared helpers of the planning tests: joint vectors in degrees, seeded random configurations,
// a segment gap by brute force, an FCL-only twin of a checker, and the independent check of a
// timed trajectory at a finer step than it was planned with.
#pragma once

#include "telearm/model/builtin_models.hpp"
#include "telearm/model/urdf_import.hpp"
#include "telearm/motion/fixtures.hpp"
#include "telearm/planning/planner.hpp"

#include <cmath>
#include <random>
#include <sstream>
#include <string>
#include <vector>

namespace telearm::planning::test {

constexpr double deg = M_PI / 180;

inline Eigen::VectorXd degrees(std::initializer_list<double> values) {
  Eigen::VectorXd q(static_cast<Eigen::Index>(values.size()));
  Eigen::Index i = 0;
  for (double v : values) q[i++] = v * deg;
  return q;
}

inline Eigen::VectorXd random_q(const RobotModel& m, std::mt19937_64& rng) {
  Eigen::VectorXd q(m.dof());
  for (int j = 0; j < m.dof(); ++j) q[j] = std::uniform_real_distribution<double>(m.actuated_joint(j).min, m.actuated_joint(j).max)(rng);
  return q;
}

inline double segment_gap(const Eigen::Vector3d& a0, const Eigen::Vector3d& a1, const Eigen::Vector3d& b0, const Eigen::Vector3d& b1) {
  double best = INFINITY;
  for (int i = 0; i <= 400; ++i) best = std::min(best, motion::point_segment_distance(a0 + (a1 - a0) * (i / 400.0), b0, b1));
  return best;
}

/// The same model and scene checked through FCL only (not our capsule code), no padding.
inline CollisionChecker fcl_only(const CollisionChecker& c) {
  CheckerOptions o;
  o.own_capsule_code = false;
  o.gripper_value = c.gripper_value();
  return CollisionChecker(c.model_ptr(), c.scene(), o);
}

struct TrajectoryCheck {
  int samples = 0, invalid = 0;
  double min_clearance_mm = INFINITY;
  std::string first_problem;
};

/// Samples `path` in time so that no joint moves more than `step_rad` between samples (the
/// planner's velocity limits bound the speed) and checks every sample with `checker`.
inline TrajectoryCheck verify_trajectory(const CollisionChecker& checker, const TimedPath& path, const Planner& planner, double step_rad,
                                         bool measure_clearance = true) {
  (void)planner;
  TrajectoryCheck out;
  CheckerWorkspace ws(checker);
  const RobotModel& robot = checker.model().robot();
  double v_max = 0;
  for (int j = 0; j < robot.dof(); ++j) v_max = std::max(v_max, robot.actuated_joint(j).max_velocity > 0 ? robot.actuated_joint(j).max_velocity : 1.0);
  const double dt = step_rad / v_max;
  Eigen::VectorXd q(robot.dof()), qd(robot.dof()), qdd(robot.dof()), prev;
  const int n = static_cast<int>(std::ceil(path.duration() / dt));
  for (int k = 0; k <= n; ++k) {
    path.sample(std::min(k * dt, path.duration()), q, qd, qdd);
    if (prev.size() && (q - prev).cwiseAbs().maxCoeff() > step_rad * (1 + 1e-9) && out.first_problem.empty())
      out.first_problem = "samples farther apart than the step";
    prev = q;
    ++out.samples;
    Invalidity why;
    if (!checker.is_valid(as_span(q), ws, &why)) {
      if (out.invalid++ == 0) {
        std::ostringstream s;
        s << "t " << k * dt << " s: " << checker.describe(why, as_span(q));
        out.first_problem = s.str();
      }
    } else if (measure_clearance && k % 10 == 0) {
      out.min_clearance_mm = std::min(out.min_clearance_mm, checker.distance(as_span(q), ws).distance_mm);
    }
  }
  return out;
}

}  // namespace telearm::planning::test
