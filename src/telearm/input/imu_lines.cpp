#include "telearm/input/imu_lines.hpp"

#include <fmt/format.h>

#include <array>
#include <charconv>
#include <cmath>
#include <numbers>
#include <optional>

namespace telearm::input {

namespace {

constexpr std::string_view kAngPrefix = "!ANG:";

bool blank(char c) { return c == ' ' || c == '\t'; }

std::string_view trim(std::string_view s) {
  while (!s.empty() && (blank(s.back()) || s.back() == '\r')) s.remove_suffix(1);
  while (!s.empty() && blank(s.front())) s.remove_prefix(1);
  return s;
}

ImuLineResult refuse(std::string what) {
  ImuLineResult r;
  r.kind = ImuLineResult::Kind::error;
  r.error = std::move(what);
  return r;
}

ImuLineResult accept(const Eigen::Quaterniond& q) {
  ImuLineResult r;
  r.kind = ImuLineResult::Kind::orientation;
  r.q_ref_device = q;
  return r;
}

// A field that must be a decimal number: its text (for the message) and the value, or an error
// saying which field and what came.
struct Number {
  std::optional<double> value;
  std::string error;
};

Number number(std::string_view field, std::string_view name) {
  Number n;
  std::string_view digits = field;
  // from_chars takes no '+'; senders formatting with a sign ("%+f") write one.
  if (digits.size() > 1 && digits[0] == '+' && digits[1] != '-' && digits[1] != '+') digits.remove_prefix(1);
  double v = 0;
  const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), v, std::chars_format::general);
  if (field.empty()) {
    n.error = fmt::format("{}: expected a decimal number, got an empty field", name);
  } else if (ec == std::errc::result_out_of_range) {
    n.error = fmt::format("{}: expected a finite number, got '{}' (out of double range)", name, imu_excerpt(field, 32));
  } else if (ec != std::errc{} || end != digits.data() + digits.size()) {
    n.error = fmt::format("{}: expected a decimal number, got '{}'", name, imu_excerpt(field, 32));
  } else if (!std::isfinite(v)) {
    n.error = fmt::format("{}: expected a finite number, got '{}'", name, imu_excerpt(field, 32));
  } else {
    n.value = v;
  }
  return n;
}

double rad(double deg) { return deg * std::numbers::pi / 180.0; }
double deg(double rad) { return rad * 180.0 / std::numbers::pi; }

// "!ANG:roll,pitch,yaw[,anything]" (the prefix already checked).
ImuLineResult parse_ang(std::string_view line) {
  std::string_view rest = line.substr(kAngPrefix.size());
  static constexpr std::array<const char*, 3> kNames{"roll", "pitch", "yaw"};
  static constexpr std::array<double, 3> kLimitsDeg{180.0, 90.0, 180.0};
  std::array<double, 3> angles_deg{};
  for (std::size_t i = 0; i < 3; ++i) {
    const std::size_t comma = rest.find(',');
    if (i < 2 && comma == std::string_view::npos)
      return refuse(fmt::format("!ANG line: expected 3 comma-separated angles in degrees (roll,pitch,yaw), got {} in '{}'",
                                i + 1, imu_excerpt(line)));
    const std::string_view field = trim(rest.substr(0, comma));
    const Number n = number(field, kNames[i]);
    if (!n.value) return refuse(fmt::format("!ANG line: {} in '{}'", n.error, imu_excerpt(line)));
    if (std::abs(*n.value) > kLimitsDeg[i] + kImuAngleSlackDeg)
      return refuse(fmt::format("!ANG line: {}: expected -{:g}..{:g} degrees, got {:g} in '{}'", kNames[i], kLimitsDeg[i],
                                kLimitsDeg[i], *n.value, imu_excerpt(line)));
    angles_deg[i] = *n.value;
    // After the yaw: the end, or the firmware's debug fields (",AN:...", ",DCM:..."), ignored.
    rest = comma == std::string_view::npos ? std::string_view{} : rest.substr(comma + 1);
  }
  const Eigen::Quaterniond q = Eigen::AngleAxisd(rad(angles_deg[2]), Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(rad(angles_deg[1]), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(rad(angles_deg[0]), Eigen::Vector3d::UnitX());
  ImuLineResult r = accept(q.normalized());
  r.ned = true;
  return r;
}

// The separator of a "Q" line: blanks with at most one comma among them, at least one character.
// Returns the characters it spans, 0 when there is none (or a second comma: an empty field).
std::size_t separator(std::string_view s, std::size_t at) {
  std::size_t i = at;
  int commas = 0;
  while (i < s.size() && (blank(s[i]) || s[i] == ',')) {
    if (s[i] == ',' && ++commas > 1) return 0;
    ++i;
  }
  return i - at;
}

// "Q w x y z" / "q,w,x,y,z" (the prefix letter and a separator after it already checked).
ImuLineResult parse_quat(std::string_view line) {
  static constexpr std::array<const char*, 4> kNames{"w", "x", "y", "z"};
  std::array<double, 4> c{};
  std::size_t at = 1;
  int fields = 0;
  while (at < line.size()) {
    const std::size_t sep = separator(line, at);
    if (sep == 0)
      return refuse(fmt::format("Q line: expected one separator (blanks or a comma) between numbers, got an empty field in '{}'",
                                imu_excerpt(line)));
    at += sep;
    if (at >= line.size())  // the line is trimmed, so this separator holds a comma: a missing field
      return refuse(fmt::format("Q line: expected a number after the last comma, got the end of the line in '{}'", imu_excerpt(line)));
    std::size_t end = at;
    while (end < line.size() && !blank(line[end]) && line[end] != ',') ++end;
    if (fields == 4)
      return refuse(fmt::format("Q line: expected 4 numbers (w x y z), got more in '{}'", imu_excerpt(line)));
    const Number n = number(line.substr(at, end - at), kNames[static_cast<std::size_t>(fields)]);
    if (!n.value) return refuse(fmt::format("Q line: {} in '{}'", n.error, imu_excerpt(line)));
    c[static_cast<std::size_t>(fields++)] = *n.value;
    at = end;
  }
  if (fields != 4)
    return refuse(fmt::format("Q line: expected 4 numbers (w x y z), got {} in '{}'", fields, imu_excerpt(line)));
  const Eigen::Quaterniond q(c[0], c[1], c[2], c[3]);
  const double norm = q.norm();  // finite: four finite doubles, hypot-like scaling in Eigen's norm
  if (!(std::abs(norm - 1.0) <= kImuQuatNormTolerance))
    return refuse(fmt::format("Q line: expected a unit quaternion (norm 1 ± {:g}), got norm {:g} in '{}'", kImuQuatNormTolerance,
                              norm, imu_excerpt(line)));
  return accept(q.normalized());
}

}  // namespace

std::string imu_excerpt(std::string_view text, std::size_t max_bytes) {
  std::string out;
  std::size_t i = 0;
  for (; i < text.size(); ++i) {
    const auto b = static_cast<unsigned char>(text[i]);
    const bool escape = b < 0x20 || b >= 0x7F || b == '\'' || b == '\\';
    if (out.size() + (escape ? 4 : 1) > max_bytes) break;
    if (escape)
      out += fmt::format("\\x{:02x}", b);
    else
      out += static_cast<char>(b);
  }
  if (i < text.size()) out += fmt::format("... ({} bytes)", text.size());
  return out;
}

ImuLineResult parse_imu_line(std::string_view raw) {
  if (raw.size() > kMaxImuLineBytes)
    return refuse(fmt::format("IMU line too long: expected at most {} bytes, got {} in '{}'", kMaxImuLineBytes, raw.size(),
                              imu_excerpt(raw)));
  const std::string_view line = trim(raw);
  if (line.substr(0, kAngPrefix.size()) == kAngPrefix) return parse_ang(line);
  if (!line.empty() && (line[0] == 'Q' || line[0] == 'q')) {
    // "Q" then a separator; "Quaternion ..." and other words are someone's text, not a Q line.
    if (line.size() == 1 || blank(line[1]) || line[1] == ',') return parse_quat(line);
  }
  return {};  // ignored: banner, offsets, blank, other sensors
}

namespace {

// One number: `decimals` fixed, or (< 0) the shortest %g that reads back as the same double.
std::string num(double v, int decimals) {
  return decimals < 0 ? fmt::format("{:.17g}", v) : fmt::format("{:.{}f}", v, decimals);
}

}  // namespace

std::string format_imu_ang_line(const Eigen::Quaterniond& q_ref_device, int decimals) {
  const Eigen::Matrix3d m = q_ref_device.normalized().toRotationMatrix();
  // The firmware's Euler_angles() (pitch = -asin(m20)), with the pitch through atan2 instead: the
  // same angle, without asin's loss of precision near ±90°. There (gimbal lock) only yaw - roll
  // (or yaw + roll) is defined and roll from m21, m22 is rounding noise, so the yaw is taken from
  // what is left once that roll and the pitch are undone: the line then still writes the rotation.
  const double roll = std::atan2(m(2, 1), m(2, 2));
  const double pitch = std::atan2(-m(2, 0), std::hypot(m(2, 1), m(2, 2)));
  const Eigen::Matrix3d rz = m * (Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) * Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
                                     .toRotationMatrix()
                                     .transpose();
  const double yaw = std::atan2(rz(1, 0), rz(0, 0));
  return fmt::format("!ANG:{},{},{}", num(deg(roll), decimals), num(deg(pitch), decimals), num(deg(yaw), decimals));
}

std::string format_imu_quat_line(const Eigen::Quaterniond& q_ref_device, bool commas, int decimals) {
  const Eigen::Quaterniond q = q_ref_device.normalized();
  const char* sep = commas ? "," : " ";
  return fmt::format("{}{}{}{}{}{}{}{}{}", commas ? "q" : "Q", sep, num(q.w(), decimals), sep, num(q.x(), decimals), sep,
                     num(q.y(), decimals), sep, num(q.z(), decimals));
}

}  // namespace telearm::input
