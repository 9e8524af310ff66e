// sincos for the kinematics hot paths: Cody-Waite reduction by pi/2 and fdlibm's minimax
// kernels, branch-free for |x| <= 1e5 rad (joint angles), std::sin/std::cos beyond.
// Why not std::sincos: glibc's call costs ~15-20 ns and does not inline; six of them alone
// would eat the FK budget. Accuracy is checked against std::sin/cos in the unit tests
// (within a few ulp).
#pragma once

#include <cmath>

namespace telearm {

inline void fast_sincos(double x, double& s_out, double& c_out) noexcept {
  if (!(std::abs(x) <= 1e5)) {  // also catches NaN, which then propagates
    s_out = std::sin(x);
    c_out = std::cos(x);
    return;
  }
  constexpr double two_over_pi = 6.36619772367581382433e-01;
  // pi/2 split in three parts; k * pio2_1 is exact for |k| < 2^20.
  constexpr double pio2_1 = 1.57079632673412561417e+00;
  constexpr double pio2_2 = 6.07710050630396597660e-11;
  constexpr double pio2_3 = 2.02226624871116645580e-21;
  const double k = std::nearbyint(x * two_over_pi);
  const double r = ((x - k * pio2_1) - k * pio2_2) - k * pio2_3;
  const double z = r * r;
  // fdlibm __kernel_sin / __kernel_cos coefficients.
  constexpr double S1 = -1.66666666666666324348e-01, S2 = 8.33333333332248946124e-03,
                   S3 = -1.98412698298579493134e-04, S4 = 2.75573137070700676789e-06,
                   S5 = -2.50507602534068634195e-08, S6 = 1.58969099521155010221e-10;
  constexpr double C1 = 4.16666666666666019037e-02, C2 = -1.38888888888741095749e-03,
                   C3 = 2.48015872894767294178e-05, C4 = -2.75573143513906633035e-07,
                   C5 = 2.08757232129817482790e-09, C6 = -1.13596475577881948265e-11;
  const double ps = S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)));
  const double sin_r = r + r * z * (S1 + z * ps);
  const double pc = z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))));
  // fdlibm's split of 1 - z/2 keeps the cosine within an ulp for |r| up to pi/4.
  const double hz = 0.5 * z;
  const double w = 1.0 - hz;
  const double cos_r = w + (((1.0 - w) - hz) + z * pc);
  const long q = static_cast<long>(k) & 3;
  // Quadrant selection without branches on the data path.
  const double sel_s[4] = {sin_r, cos_r, -sin_r, -cos_r};
  const double sel_c[4] = {cos_r, -sin_r, -cos_r, sin_r};
  s_out = sel_s[q];
  c_out = sel_c[q];
}

}  // namespace telearm
