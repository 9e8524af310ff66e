// sincos, atan2 and rounding for the kinematics hot paths, inlined: glibc's calls cost
// 15-25 ns each and cannot overlap with the surrounding arithmetic, and FK and IK make 6 to 20
// of them. sincos: Cody-Waite reduction by pi/2 and fdlibm's minimax kernels, branch-free for
// |x| <= 1e5 rad, std::sin/std::cos beyond. atan2: fdlibm's atan kernel after reduction to
// [0, 1]. Accuracy is checked against libm in the unit tests (within a few ulp).
#pragma once

#include <bit>
#include <cmath>
#include <cstdint>

#include <emmintrin.h>

namespace telearm {

/// Nearest integer (ties to even) as a double, for |x| < 2^51, without a libm call.
inline double fast_round(double x) noexcept {
  constexpr double shifter = 6755399441055744.0;  // 1.5 * 2^52
  return (x + shifter) - shifter;
}

// Two-lane (SSE2) vectors, GCC/Clang vector extensions: the kernels below run two angles at
// once and select with bit masks instead of branches (random quadrants and reduction
// intervals mispredict about half the time, ~20 cycles each).
using v2d = double __attribute__((vector_size(16)));
using v2i = std::int64_t __attribute__((vector_size(16)));

namespace trig_detail {
// Masks (lanes all ones or all zeros, from comparisons) are combined with the SSE2 intrinsics:
// GCC's vector `&` on comparison results re-normalises each lane to 0/-1 through scalar
// registers first (a dozen instructions instead of one pand).
[[gnu::always_inline]] inline __m128i as_m128i(v2i x) noexcept { return std::bit_cast<__m128i>(x); }
[[gnu::always_inline]] inline v2i mask_and(v2i a, v2i b) noexcept {
  return std::bit_cast<v2i>(_mm_and_si128(as_m128i(a), as_m128i(b)));
}
[[gnu::always_inline]] inline v2d select(v2i mask, v2d a, v2d b) noexcept {  // mask ? a : b per lane
  const __m128i ai = std::bit_cast<__m128i>(a), bi = std::bit_cast<__m128i>(b);
  return std::bit_cast<v2d>(_mm_xor_si128(bi, _mm_and_si128(_mm_xor_si128(ai, bi), as_m128i(mask))));
}
[[gnu::always_inline]] inline v2d vabs(v2d x) noexcept {
  return std::bit_cast<v2d>(std::bit_cast<v2i>(x) & v2i{0x7fffffffffffffff, 0x7fffffffffffffff});
}
[[gnu::always_inline]] inline v2d flip_sign(v2d x, v2i sign_bits) noexcept {
  return std::bit_cast<v2d>(std::bit_cast<v2i>(x) ^ sign_bits);
}
}  // namespace trig_detail

/// The kernel of fast_sincos2 for |x| <= 1e5 rad (callers check the range).
[[gnu::always_inline]] inline void fast_sincos2_in_range(v2d x, v2d& s_out, v2d& c_out) noexcept {
  using namespace trig_detail;
  constexpr double two_over_pi = 6.36619772367581382433e-01;
  constexpr double shifter = 6755399441055744.0;  // 1.5 * 2^52, as in fast_round
  // pi/2 in two parts (fdlibm's medium-range split); k * pio2_1 is exact for |k| < 2^20, and
  // k * pio2_1t errs by under 1e-21 rad for |x| <= 1e5.
  constexpr double pio2_1 = 1.57079632673412561417e+00;
  constexpr double pio2_1t = 6.07710050650619224932e-11;
  const v2d shifted = x * two_over_pi + shifter;
  const v2d k = shifted - shifter;  // fast_round(x * 2/pi)
  // k's low bits sit in the mantissa of `shifted` (two's complement modulo 2^51).
  const v2i q = std::bit_cast<v2i>(shifted);
  // x - k * pio2_1 is exact.
  const v2d r = (x - k * pio2_1) - k * pio2_1t;
  const v2d z = r * r, z2 = z * z, z4 = z2 * z2;
  // fdlibm __kernel_sin / __kernel_cos coefficients, the polynomials in z evaluated by Estrin's
  // scheme (three levels instead of six Horner steps: half the latency, the same accuracy --
  // the reordered terms are below an ulp of the result).
  constexpr double S1 = -1.66666666666666324348e-01, S2 = 8.33333333332248946124e-03,
                   S3 = -1.98412698298579493134e-04, S4 = 2.75573137070700676789e-06,
                   S5 = -2.50507602534068634195e-08, S6 = 1.58969099521155010221e-10;
  constexpr double C1 = 4.16666666666666019037e-02, C2 = -1.38888888888741095749e-03,
                   C3 = 2.48015872894767294178e-05, C4 = -2.75573143513906633035e-07,
                   C5 = 2.08757232129817482790e-09, C6 = -1.13596475577881948265e-11;
  const v2d ps = (S1 + S2 * z) + z2 * (S3 + S4 * z) + z4 * (S5 + S6 * z);
  const v2d sin_r = r + (r * z) * ps;
  const v2d pc = z * ((C1 + C2 * z) + z2 * (C3 + C4 * z) + z4 * (C5 + C6 * z));
  // fdlibm's split of 1 - z/2 keeps the cosine within an ulp for |r| up to pi/4.
  const v2d hz = 0.5 * z;
  const v2d w = 1.0 - hz;
  const v2d cos_r = w + (((1.0 - w) - hz) + z * pc);
  // Quadrant q: (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s).
  const v2i odd = -(q & 1);
  const v2d s0 = select(odd, cos_r, sin_r), c0 = select(odd, sin_r, cos_r);
  s_out = flip_sign(s0, (q & 2) << 62);
  c_out = flip_sign(c0, ((q + 1) & 2) << 62);
}

/// sin and cos of two angles (lane by lane the same as fast_sincos). Branch-free for
/// |x| <= 1e5 rad; lanes beyond (or NaN) take std::sin/std::cos.
[[gnu::always_inline]] inline void fast_sincos2(v2d x, v2d& s_out, v2d& c_out) noexcept {
  using namespace trig_detail;
  fast_sincos2_in_range(x, s_out, c_out);
  const v2i in_range = vabs(x) <= 1e5;  // false for NaN
  if (_mm_movemask_pd(std::bit_cast<__m128d>(in_range)) != 3) [[unlikely]] {
    for (int i = 0; i < 2; ++i)
      if (!in_range[i]) {
        s_out[i] = std::sin(x[i]);
        c_out[i] = std::cos(x[i]);
      }
  }
}

inline void fast_sincos(double x, double& s_out, double& c_out) noexcept {
  v2d s, c;
  fast_sincos2(v2d{x, x}, s, c);
  s_out = s[0];
  c_out = c[0];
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

namespace trig_detail {
// The branchy scalar atan2 (same arithmetic): the fallback for lanes with both arguments zero.
inline double atan2_scalar(double y, double x) noexcept {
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
}  // namespace trig_detail

/// Both lanes of a mask set (one movmskpd).
[[gnu::always_inline]] inline bool all_lanes(v2i mask) noexcept {
  return _mm_movemask_pd(std::bit_cast<__m128d>(mask)) == 3;
}

/// atan2 of two lanes, branch-free: one division reduces min/max(|x|, |y|) to
/// |u| <= tan(pi/8) (u = n/d, or (n - d)/(n + d) = tan(atan(n/d) - pi/4)), fdlibm's atan
/// polynomial (valid to |u| < 7/16) does the rest and masks place the octant. Within an ulp
/// or two of std::atan2. Lanes with both arguments zero or a non-finite argument take the
/// scalar path (the same results as std::atan2 there).
[[gnu::always_inline]] inline v2d fast_atan2_2(v2d y, v2d x) noexcept {
  using namespace trig_detail;
  constexpr double aT[11] = {3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01,
                             -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02,
                             6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02,
                             -3.65315727442169155270e-02, 1.62858201153657823623e-02};
  constexpr double pio4_hi = 7.85398163397448278999e-01, pio4_lo = 3.06161699786838301793e-17;
  constexpr double pi = 3.14159265358979311600e+00, pi_lo = 1.2246467991473531772e-16;
  constexpr double pio2 = 1.57079632679489655800e+00, pio2_lo = 6.12323399573676603587e-17;
  constexpr double tan_pio8 = 4.14213562373095034e-01;
  const v2d ax = vabs(x), ay = vabs(y);
  const v2i swap = ay > ax;
  const v2d n = select(swap, ax, ay), d = select(swap, ay, ax);  // n <= d
  const v2i big = n > tan_pio8 * d;
  const v2d u = select(big, n - d, n) / select(big, n + d, d);
  const v2d hi = std::bit_cast<v2d>(mask_and(big, std::bit_cast<v2i>(v2d{pio4_hi, pio4_hi})));
  const v2d lo = std::bit_cast<v2d>(mask_and(big, std::bit_cast<v2i>(v2d{pio4_lo, pio4_lo})));
  const v2d z = u * u, w = z * z, w2 = w * w, w4 = w2 * w2;
  // fdlibm's odd/even split of the atan polynomial, each half by Estrin's scheme.
  const v2d s1 = z * ((aT[0] + w * aT[2]) + w2 * (aT[4] + w * aT[6]) + w4 * (aT[8] + w * aT[10]));
  const v2d s2 = w * ((aT[1] + w * aT[3]) + w2 * (aT[5] + w * aT[7]) + w4 * aT[9]);
  const v2d at = hi - ((u * (s1 + s2) - lo) - u);  // atan(n / d) in [0, pi/4]
  v2d r = select(swap, pio2 - (at - pio2_lo), at);
  r = select(x < 0.0, pi - (r - pi_lo), r);
  r = select(y < 0.0, -r, r);
  // Rare lanes: both zero (0 / 0 above) or inf/NaN arguments (comparisons with NaN fail).
  const v2i ok = mask_and(mask_and(d > 0.0, d <= 1.7e308), n <= d);
  if (!all_lanes(ok)) [[unlikely]] {
    for (int i = 0; i < 2; ++i)
      if (!ok[i]) r[i] = atan2_scalar(y[i], x[i]);
  }
  return r;
}

/// atan2(y, x) in [-pi, pi], as std::atan2 for finite arguments (atan2(0, 0) = 0; -0 for y is
/// treated as +0). Non-finite arguments go to std::atan2.
[[gnu::always_inline]] inline double fast_atan2(double y, double x) noexcept {
  return fast_atan2_2(v2d{y, y}, v2d{x, x})[0];
}

}  // namespace telearm

