// sincos, atan2 and rounding for the kinematics hot paths, inlined: glibc's calls cost
// 15-25 ns each and cannot overlap with the surrounding arithmetic, and FK and IK make 6 to 20
// of them. sincos: Cody-Waite reduction by pi/2 and fdlibm's minimax kernels, branch-free for
// |x| <= 1e5 rad, std::sin/std::cos beyond. atan2: fdlibm's atan kernel after reduction to
// [0, 1]. Accuracy is checked against libm in the unit tests (within a few ulp).
#pragma once

#include <cmath>

namespace telearm {

/// Nearest integer (ties to even) as a double, for |x| < 2^51, without a libm call.
inline double fast_round(double x) noexcept {
  constexpr double shifter = 6755399441055744.0;  // 1.5 * 2^52
  return (x + shifter) - shifter;
}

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
  const double k = fast_round(x * two_over_pi);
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
  // Quadrant q: (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s). Sign flips by xor of the
  // sign bit keep this free of branches and memory round trips.
  const unsigned long q = static_cast<unsigned long>(static_cast<long>(k)) & 3u;
  const double s0 = (q & 1u) ? cos_r : sin_r;
  const double c0 = (q & 1u) ? sin_r : cos_r;
  s_out = (q & 2u) ? -s0 : s0;
  c_out = ((q + 1u) & 2u) ? -c0 : c0;
}

/// atan of t in [0, 1] (fdlibm s_atan.c, its first three reduction intervals).
[[gnu::always_inline]] inline double fast_atan_unit(double t) noexcept {
  constexpr double aT[11] = {3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01,
                             -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02,
                             6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02,
                             -3.65315727442169155270e-02, 1.62858201153657823623e-02};
  // atan(0.5), atan(1) split into high and low parts
  constexpr double hi0 = 4.63647609000806093515e-01, lo0 = 2.26987774529616870924e-17;
  constexpr double hi1 = 7.85398163397448278999e-01, lo1 = 3.06161699786838301793e-17;
  double x = t, hi = 0, lo = 0;
  bool reduced = true;
  if (t < 0.4375) {
    reduced = false;
  } else if (t < 0.6875) {  // atan(t) = atan(0.5) + atan((2t - 1) / (2 + t))
    x = (2.0 * t - 1.0) / (2.0 + t);
    hi = hi0;
    lo = lo0;
  } else {  // atan(t) = atan(1) + atan((t - 1) / (t + 1))
    x = (t - 1.0) / (t + 1.0);
    hi = hi1;
    lo = lo1;
  }
  const double z = x * x, w = z * z;
  const double s1 = z * (aT[0] + w * (aT[2] + w * (aT[4] + w * (aT[6] + w * (aT[8] + w * aT[10])))));
  const double s2 = w * (aT[1] + w * (aT[3] + w * (aT[5] + w * (aT[7] + w * aT[9]))));
  if (!reduced) return x - x * (s1 + s2);
  return hi - ((x * (s1 + s2) - lo) - x);
}

/// atan2(y, x) in [-pi, pi], as std::atan2 for finite arguments (atan2(0, 0) = 0; -0 for y is
/// treated as +0). Non-finite arguments go to std::atan2.
[[gnu::always_inline]] inline double fast_atan2(double y, double x) noexcept {
  const double ax = std::abs(x), ay = std::abs(y);
  if (!(ax <= 1.7e308 && ay <= 1.7e308)) return std::atan2(y, x);  // inf, NaN
  constexpr double pi = 3.14159265358979311600e+00, pi_lo = 1.2246467991473531772e-16;
  constexpr double pio2 = 1.57079632679489655800e+00, pio2_lo = 6.12323399573676603587e-17;
  double r;
  if (ay <= ax) {
    if (ax == 0) return x < 0 || std::signbit(x) ? (std::signbit(y) ? -pi : pi) : y;  // y = +-0
    r = fast_atan_unit(ay / ax);
  } else {
    r = pio2 - (fast_atan_unit(ax / ay) - pio2_lo);
  }
  if (x < 0) r = pi - (r - pi_lo);
  return y < 0 ? -r : r;
}

}  // namespace telearm

