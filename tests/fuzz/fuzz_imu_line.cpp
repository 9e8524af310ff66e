// libFuzzer target: the serial IMU line parser (src/telearm/input/imu_lines.hpp: parse_imu_line,
// the function SerialImu calls for every line) on arbitrary bytes. Checks that it never throws;
// that an over-long line is always refused; that a line is ignored only when it does not begin
// like either format; that an accepted line gives a finite unit quaternion which, written again
// in both formats at round-trip precision, parses back to the same rotation; that a trailing
// "\r" changes nothing; and that a refusal begins with its format's name, says what was
// expected, holds no control bytes and is short (input is only quoted in excerpts).
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "fuzz/fuzz_invariant.hpp"
#include "telearm/input/imu_lines.hpp"

namespace in = telearm::input;

namespace {

bool starts_with(std::string_view s, std::string_view p) { return s.substr(0, p.size()) == p; }

std::string_view trimmed(std::string_view s) {
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  return s;
}

bool looks_like_a_format(std::string_view line) {
  const std::string_view t = trimmed(line);
  if (starts_with(t, "!ANG:")) return true;
  return !t.empty() && (t[0] == 'Q' || t[0] == 'q') && (t.size() == 1 || t[1] == ' ' || t[1] == '\t' || t[1] == ',');
}

void check_error(std::string_view line, const std::string& e) {
  INVARIANT(!e.empty(), "refused with an empty error");
  INVARIANT(starts_with(e, "!ANG line: ") || starts_with(e, "Q line: ") || starts_with(e, "IMU line too long: "),
            "error without its format's name: %s", e.c_str());
  INVARIANT(e.find("expected") != std::string::npos, "error says nothing expected: %s", e.c_str());
  for (const char c : e) INVARIANT(static_cast<unsigned char>(c) >= 0x20 && c != 0x7F, "control byte in error: %s", e.c_str());
  INVARIANT(e.size() < 400, "error of %zu bytes for a %zu-byte line", e.size(), line.size());
}

void check_orientation(const Eigen::Quaterniond& q) {
  INVARIANT(std::isfinite(q.w()) && std::isfinite(q.x()) && std::isfinite(q.y()) && std::isfinite(q.z()), "non-finite quaternion");
  INVARIANT(std::abs(q.norm() - 1.0) < 1e-12, "quaternion norm %.17g", q.norm());
  for (const std::string& again : {in::format_imu_ang_line(q), in::format_imu_quat_line(q), in::format_imu_quat_line(q, true)}) {
    const in::ImuLineResult r = in::parse_imu_line(again);
    INVARIANT(r.is_orientation(), "re-formatted line refused: %s -> %s", again.c_str(), r.error.c_str());
    INVARIANT(r.q_ref_device.angularDistance(q) < 1e-9, "re-formatted line is %.3g rad off: %s", r.q_ref_device.angularDistance(q),
              again.c_str());
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view line(reinterpret_cast<const char*>(data), size);
  in::ImuLineResult r;
  try {
    r = in::parse_imu_line(line);
  } catch (const std::exception& e) {
    INVARIANT(false, "parse threw: %s", e.what());
  }
  if (size > in::kMaxImuLineBytes) INVARIANT(r.is_error(), "over-long line (%zu bytes) not refused", size);
  if (r.is_ignored()) INVARIANT(!looks_like_a_format(line), "a line that begins like a format was ignored");
  if (r.is_error()) check_error(line, r.error);
  if (r.is_orientation()) {
    INVARIANT(r.error.empty(), "accepted with an error: %s", r.error.c_str());
    check_orientation(r.q_ref_device);
  }
  if (size < in::kMaxImuLineBytes) {
    const in::ImuLineResult cr = in::parse_imu_line(std::string(line) + "\r");
    INVARIANT(cr.kind == r.kind, "a trailing \\r changed the result");
    if (r.is_orientation()) INVARIANT(cr.q_ref_device.isApprox(r.q_ref_device, 0.0), "a trailing \\r changed the rotation");
  }
  return 0;
}
