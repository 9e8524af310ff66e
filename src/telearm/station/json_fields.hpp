// Strict reading of one JSON object (a scene item, an operator message): every field is looked
// up by name with the expected type, a missing or mistyped one throws std::invalid_argument that
// names where it was, the field and what came, and finish() refuses keys nobody asked for.
#pragma once

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <set>
#include <string>
#include <vector>

namespace telearm::station {

class JsonFields {
 public:
  /// `allowed_extra`: keys finish() accepts without reading them (e.g. "type", "id", "t_s").
  JsonFields(const nlohmann::json& object, std::string where, std::set<std::string> allowed_extra = {});

  [[nodiscard]] bool has(const std::string& key) const { return object_.contains(key); }
  const nlohmann::json& at(const std::string& key);
  std::string string(const std::string& key);
  std::string string_or(const std::string& key, const std::string& fallback);
  /// One of `choices` (the message lists them).
  std::string choice(const std::string& key, const std::vector<std::string>& choices);
  double number(const std::string& key);
  double number_in(const std::string& key, double lo, double hi);
  double number_or(const std::string& key, double fallback, double lo, double hi);
  double positive(const std::string& key);
  /// Exactly `count` finite numbers.
  std::vector<double> numbers(const std::string& key, std::size_t count);
  Eigen::Vector3d vec3(const std::string& key);
  Eigen::Vector3d unit(const std::string& key);  // non-zero, normalised
  void box(Eigen::Vector3d& min, Eigen::Vector3d& max);  // "min_mm" < "max_mm" per axis
  /// Throws for any key that was neither read nor allowed.
  void finish() const;
  [[nodiscard]] const std::string& where() const { return where_; }

 private:
  const nlohmann::json& object_;
  std::string where_;
  std::set<std::string> used_;
};

}  // namespace telearm::station
