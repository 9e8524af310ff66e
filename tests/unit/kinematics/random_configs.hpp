// Seeded random joint configurations within a model's limits, shared by the kinematics tests.
#pragma once

#include "telearm/model/robot_model.hpp"

#include <random>
#include <vector>

namespace telearm::testing {

inline std::vector<double> random_config(const RobotModel& m, std::mt19937_64& rng) {
  std::vector<double> q(static_cast<size_t>(m.dof()));
  for (int i = 0; i < m.dof(); ++i) {
    const Joint& j = m.actuated_joint(i);
    q[static_cast<size_t>(i)] = std::uniform_real_distribution<double>(j.min, j.max)(rng);
  }
  return q;
}

}  // namespace telearm::testing
