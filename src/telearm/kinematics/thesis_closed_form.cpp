// T06 of the thesis arm expanded by hand (derivation in docs/kinematics.md).
#include "telearm/kinematics/thesis_closed_form.hpp"

#include <cmath>

namespace telearm {

Eigen::Isometry3d thesis_fk_closed_form(const ThesisLinkLengths& L, const std::array<double, 6>& q) noexcept {
  const double c1 = std::cos(q[0]), s1 = std::sin(q[0]);
  const double c2 = std::cos(q[1]), s2 = std::sin(q[1]);
  const double c23 = std::cos(q[1] + q[2]), s23 = std::sin(q[1] + q[2]);
  const double c4 = std::cos(q[3]), s4 = std::sin(q[3]);
  const double c5 = std::cos(q[4]), s5 = std::sin(q[4]);
  const double c6 = std::cos(q[5]), s6 = std::sin(q[5]);

  const double nx = c1 * c23 * (c4 * c5 * c6 + s4 * s6) - s1 * (s4 * c5 * c6 - c4 * s6) - c1 * s23 * s5 * c6;
  const double ny = s1 * c23 * (c4 * c5 * c6 + s4 * s6) + c1 * (s4 * c5 * c6 - c4 * s6) - s1 * s23 * s5 * c6;
  const double nz = s23 * (c4 * c5 * c6 + s4 * s6) + c23 * s5 * c6;

  const double sx = c1 * c23 * (-c4 * c5 * s6 + s4 * c6) - s1 * (-s4 * c5 * s6 - c4 * c6) + c1 * s23 * s5 * s6;
  const double sy = s1 * c23 * (-c4 * c5 * s6 + s4 * c6) + c1 * (-s4 * c5 * s6 - c4 * c6) + s1 * s23 * s5 * s6;
  const double sz = s23 * (-c4 * c5 * s6 + s4 * c6) - c23 * s5 * s6;

  const double ax = c1 * c23 * c4 * s5 - s1 * s4 * s5 + c1 * s23 * c5;
  const double ay = s1 * c23 * c4 * s5 + c1 * s4 * s5 + s1 * s23 * c5;
  const double az = s23 * c4 * s5 - c23 * c5;

  const double r = L.a2_mm * c2 + L.a3_mm * c23;  // reach of the wrist centre in the arm plane
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() << nx, sx, ax, ny, sy, ay, nz, sz, az;
  T.translation() << c1 * r + L.d6_mm * ax, s1 * r + L.d6_mm * ay, L.a2_mm * s2 + L.a3_mm * s23 + L.d6_mm * az;
  return T;
}

}  // namespace telearm
