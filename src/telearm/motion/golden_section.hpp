// golden_section.hpp — the minimum of a convex function of one parameter on [lo, hi] by
// golden-section search with a fixed count of steps (no allocation: the control loop's distance
// queries use it), the two ends included: golden section never evaluates them, and the minimum
// of a distance along a segment is often at one. The bracket shrinks by 0.618 a step.
#pragma once

#include <initializer_list>

namespace telearm::motion {

struct LineMinimum {
  double t = 0;  // where
  double f = 0;  // the value there
};

template <class F>
LineMinimum golden_section_min(F&& f, int steps, double lo = 0, double hi = 1) noexcept {
  constexpr double g = 0.6180339887498949;  // (sqrt(5) - 1) / 2
  const double a = lo, b = hi;  // the ends, evaluated last
  double x1 = hi - g * (hi - lo), x2 = lo + g * (hi - lo), f1 = f(x1), f2 = f(x2);
  for (int i = 0; i < steps; ++i) {
    if (f1 <= f2) {
      hi = x2;
      x2 = x1;
      f2 = f1;
      x1 = hi - g * (hi - lo);
      f1 = f(x1);
    } else {
      lo = x1;
      x1 = x2;
      f1 = f2;
      x2 = lo + g * (hi - lo);
      f2 = f(x2);
    }
  }
  LineMinimum best = f1 <= f2 ? LineMinimum{x1, f1} : LineMinimum{x2, f2};
  for (const double e : {a, b})
    if (const double fe = f(e); fe < best.f) best = {e, fe};
  return best;
}

}  // namespace telearm::motion
