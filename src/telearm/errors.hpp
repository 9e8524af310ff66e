// The one way telearm's readers (model files, URDF, calibrations, scenes, JSON fields) refuse
// bad input: std::invalid_argument whose message starts with where the input came from.
#pragma once

#include <fmt/format.h>

#include <stdexcept>
#include <string>

namespace telearm {

/// Throws std::invalid_argument("<where>: <what>").
[[noreturn]] inline void fail(const std::string& where, const std::string& what) {
  throw std::invalid_argument(fmt::format("{}: {}", where, what));
}

}  // namespace telearm
