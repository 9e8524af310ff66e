// Strict reading of calibration files (telearm's own and LeRobot's, calibration.cpp and
// lerobot_calibration.cpp): one message style for both — "WHERE: field 'range_max' must be an
// integer 0..4095, got 4096". Internal to src/telearm/station.
#pragma once

#include "telearm/errors.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace telearm::calibration_json {

/// `key` of `object` as an integer in lo..hi; anything else (missing, a float, a string, out of
/// range, an unsigned too large for a long) fails naming the field, the range and what came.
inline int integer(const nlohmann::json& object, const char* key, const std::string& where, long lo, long hi) {
  if (!object.contains(key)) fail(where, fmt::format("missing field '{}' (expected an integer {}..{})", key, lo, hi));
  const nlohmann::json& v = object[key];
  if (!v.is_number_integer()) fail(where, fmt::format("field '{}' must be an integer {}..{}, got {}", key, lo, hi, v.dump()));
  const long x = v.is_number_unsigned() ? static_cast<long>(std::min<std::uint64_t>(v.get<std::uint64_t>(), 1ul << 40)) : v.get<long>();
  if (x < lo || x > hi) fail(where, fmt::format("field '{}' must be an integer {}..{}, got {}", key, lo, hi, x));
  return static_cast<int>(x);
}

}  // namespace telearm::calibration_json
