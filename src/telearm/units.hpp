// Unit constants shared across telearm: angles are radians inside, degrees at the edges (files,
// messages, the CLI); lengths are mm.
#pragma once

#include <cmath>

namespace telearm {

/// Radians per degree: `deg * kDeg` is radians, `rad / kDeg` degrees.
inline constexpr double kDeg = M_PI / 180.0;

}  // namespace telearm
