// The thesis's closed-form expansion of T06 for its arm (docs/thesis.md §2-3), written out in products
// of c_i and s_i. Independent of the matrix-product FK on purpose: thesis experiment 1 is
// that the two agree, and the unit tests check it.
#pragma once

#include <Eigen/Geometry>

#include <array>

namespace telearm {

struct ThesisLinkLengths {
  double a2_mm, a3_mm, d6_mm;
};

/// q: the six DH joint angles (rad). Returns T06 = [n s a p].
Eigen::Isometry3d thesis_fk_closed_form(const ThesisLinkLengths& L, const std::array<double, 6>& q) noexcept;

}  // namespace telearm
