#include "telearm/errors.hpp"
#include "telearm/station/json_fields.hpp"

#include "telearm/api/messages.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <cmath>
#include <stdexcept>

namespace telearm::station {

using nlohmann::json;

namespace {
using api::shown;  // one way to quote a value in an error (src/telearm/api)
}  // namespace

JsonFields::JsonFields(const json& object, std::string where, std::set<std::string> allowed_extra)
    : object_(object), where_(std::move(where)), used_(std::move(allowed_extra)) {
  if (!object_.is_object()) fail(where_, fmt::format("expected a JSON object, got {}", shown(object_)));
}

const json& JsonFields::at(const std::string& key) {
  used_.insert(key);
  const auto it = object_.find(key);
  if (it == object_.end()) fail(where_, fmt::format("missing field \"{}\"", key));
  return *it;
}

std::string JsonFields::string(const std::string& key) {
  const json& v = at(key);
  if (!v.is_string()) fail(where_, fmt::format("\"{}\": expected a string, got {}", key, shown(v)));
  return v.get<std::string>();
}

std::string JsonFields::string_or(const std::string& key, const std::string& fallback) {
  return has(key) ? string(key) : fallback;
}

std::string JsonFields::choice(const std::string& key, const std::vector<std::string>& choices) {
  const std::string s = string(key);
  for (const std::string& c : choices)
    if (s == c) return s;
  fail(where_, fmt::format("\"{}\": expected one of {}, got \"{}\"", key, fmt::join(choices, " | "), s));
}

double JsonFields::number(const std::string& key) {
  const json& v = at(key);
  if (!v.is_number()) fail(where_, fmt::format("\"{}\": expected a number, got {}", key, shown(v)));
  const double d = v.get<double>();
  if (!std::isfinite(d)) fail(where_, fmt::format("\"{}\": expected a finite number", key));
  return d;
}

double JsonFields::number_in(const std::string& key, double lo, double hi) {
  const double d = number(key);
  if (!(d >= lo && d <= hi)) fail(where_, fmt::format("\"{}\": expected a number in [{}, {}], got {}", key, lo, hi, d));
  return d;
}

double JsonFields::number_or(const std::string& key, double fallback, double lo, double hi) {
  return has(key) ? number_in(key, lo, hi) : fallback;
}

double JsonFields::positive(const std::string& key) {
  const double d = number(key);
  if (!(d > 0)) fail(where_, fmt::format("\"{}\": expected a positive number, got {}", key, d));
  return d;
}

std::vector<double> JsonFields::numbers(const std::string& key, std::size_t count) {
  const json& v = at(key);
  if (!v.is_array() || v.size() != count)
    fail(where_, fmt::format("\"{}\": expected an array of {} finite numbers, got {}", key, count,
                             v.is_array() ? fmt::format("{} elements", v.size()) : shown(v)));
  std::vector<double> out(count);
  for (std::size_t i = 0; i < count; ++i) {
    const json& e = v[i];
    if (!e.is_number() || !std::isfinite(e.get<double>()))
      fail(where_, fmt::format("\"{}\"[{}]: expected a finite number, got {}", key, i, shown(e)));
    out[i] = e.get<double>();
  }
  return out;
}

Eigen::Vector3d JsonFields::vec3(const std::string& key) {
  const std::vector<double> v = numbers(key, 3);
  return {v[0], v[1], v[2]};
}

Eigen::Vector3d JsonFields::unit(const std::string& key) {
  const Eigen::Vector3d v = vec3(key);
  if (!(v.norm() > 1e-9)) fail(where_, fmt::format("\"{}\": expected a non-zero vector", key));
  return v.normalized();
}

void JsonFields::box(Eigen::Vector3d& min, Eigen::Vector3d& max) {
  min = vec3("min_mm");
  max = vec3("max_mm");
  for (int i = 0; i < 3; ++i)
    if (!(min[i] < max[i])) fail(where_, fmt::format("\"min_mm\"[{0}] = {1} must be below \"max_mm\"[{0}] = {2}", i, min[i], max[i]));
}

void JsonFields::finish() const {
  for (const auto& [key, value] : object_.items())
    if (!used_.count(key)) fail(where_, fmt::format("unknown field \"{}\"", key));
}

}  // namespace telearm::station
