// parse_imu_line (src/telearm/input/imu_lines.hpp) against things it does not compute itself:
// the MinIMU-9 AHRS firmware's own Euler_angles() formulas (DCM.ino) applied to the parsed
// rotation, the physical meaning of its axes (NED earth, forward-right-down body), Eigen
// AngleAxis products built here, and a seeded round-trip property over both line formats.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <string>

#include "telearm/input/imu_lines.hpp"

using namespace telearm::input;

namespace {

constexpr double kPi = std::numbers::pi;
double rad(double deg) { return deg * kPi / 180.0; }
double deg(double r) { return r * 180.0 / kPi; }

Eigen::Quaterniond parsed(const std::string& line) {
  const ImuLineResult r = parse_imu_line(line);
  EXPECT_TRUE(r.is_orientation()) << line << " -> " << r.error;
  return r.q_ref_device;
}

std::string error_of(const std::string& line) {
  const ImuLineResult r = parse_imu_line(line);
  EXPECT_TRUE(r.is_error()) << "accepted or ignored: " << line;
  return r.error;
}

// The firmware's Euler_angles() (MinIMU9AHRS/DCM.ino), on the DCM of the parsed quaternion.
struct Euler {
  double roll, pitch, yaw;  // degrees
};
Euler firmware_euler(const Eigen::Quaterniond& q) {
  const Eigen::Matrix3d dcm = q.toRotationMatrix();
  return {deg(std::atan2(dcm(2, 1), dcm(2, 2))), deg(-std::asin(dcm(2, 0))), deg(std::atan2(dcm(1, 0), dcm(0, 0)))};
}

}  // namespace

TEST(ImuAngLine, FirmwareEulerFormulasReadBackTheAngles) {
  for (const auto& [r, p, y] : {std::tuple{10.0, 20.0, 30.0}, {-170.0, 45.5, -90.25}, {0.0, -89.0, 179.0}, {123.0, 0.0, -45.0}}) {
    const Eigen::Quaterniond q = parsed(fmt::format("!ANG:{},{},{}", r, p, y));
    EXPECT_NEAR(q.norm(), 1.0, 1e-12);
    const Euler e = firmware_euler(q);
    EXPECT_NEAR(e.roll, r, 1e-9);
    EXPECT_NEAR(e.pitch, p, 1e-9);
    EXPECT_NEAR(e.yaw, y, 1e-9);
  }
}

TEST(ImuAngLine, EqualsTheZyxAngleAxisProduct) {
  const Eigen::Quaterniond q = parsed("!ANG:-12.5,33.25,147.75");
  // Rotating a vector by roll about x first, then pitch about y, then yaw about z (fixed axes).
  const Eigen::Vector3d v(0.3, -1.2, 2.0);
  const Eigen::Vector3d expect = Eigen::AngleAxisd(rad(147.75), Eigen::Vector3d::UnitZ()) *
                                 (Eigen::AngleAxisd(rad(33.25), Eigen::Vector3d::UnitY()) *
                                  (Eigen::AngleAxisd(rad(-12.5), Eigen::Vector3d::UnitX()) * v));
  EXPECT_LT((q * v - expect).norm(), 1e-12);
}

TEST(ImuAngLine, AxesMeanWhatTheFirmwareSays) {
  // NED earth, body x forward, y right, z down (MinIMU9AHRS.ino's default SENSOR_SIGN).
  const Eigen::Vector3d fwd = Eigen::Vector3d::UnitX(), right = Eigen::Vector3d::UnitY();
  // Positive pitch: nose up, i.e. forward gains an upward (-z in NED) part.
  EXPECT_LT((parsed("!ANG:0,30,0") * fwd - Eigen::Vector3d(std::cos(rad(30)), 0, -std::sin(rad(30)))).norm(), 1e-12);
  // Positive roll: right wing down, i.e. right gains a downward (+z) part.
  EXPECT_LT((parsed("!ANG:30,0,0") * right - Eigen::Vector3d(0, std::cos(rad(30)), std::sin(rad(30)))).norm(), 1e-12);
  // Positive yaw: clockwise seen from above, north (x) turning to east (y).
  EXPECT_LT((parsed("!ANG:0,0,90") * fwd - Eigen::Vector3d::UnitY()).norm(), 1e-12);
}

TEST(ImuAngLine, FirmwareOutputWithDebugFieldsAndCrLf) {
  const Eigen::Quaterniond plain = parsed("!ANG:1.23,-4.56,178.90");
  // PRINT_ANALOGS and PRINT_DCM append their fields; Serial.println ends with "\r".
  const Eigen::Quaterniond an = parsed("!ANG:1.23,-4.56,178.90,AN:12,-3,4,5,6,255,100.00,-20.00,300.00\r");
  const Eigen::Quaterniond dcm = parsed("!ANG:1.23,-4.56,178.90,DCM:1.00,0.00,0.00,0.00,1.00,0.00,0.00,0.00,1.00");
  EXPECT_LT(plain.angularDistance(an), 1e-15);
  EXPECT_LT(plain.angularDistance(dcm), 1e-15);
  const Euler e = firmware_euler(plain);
  EXPECT_NEAR(e.yaw, 178.90, 1e-9);
}

TEST(ImuLine, OtherLinesAreIgnored) {
  for (const char* line : {"Pololu MinIMU-9 + Arduino AHRS", "-12", "255", "", "\r", "   ", "Quaternion demo v2",
                           "!,AN:1,2,3,4,5,6,1.0,2.0,3.0", "#comment", "!ANGLE 3", "$GPGGA,123519,4807.038,N"}) {
    const ImuLineResult r = parse_imu_line(line);
    EXPECT_TRUE(r.is_ignored()) << "'" << line << "': " << r.error;
  }
}

TEST(ImuQuatLine, BothSpellingsAndNormalisation) {
  const Eigen::Quaterniond z90(Eigen::AngleAxisd(kPi / 2, Eigen::Vector3d::UnitZ()));
  const double h = std::sqrt(0.5);
  EXPECT_LT(parsed(fmt::format("Q {} 0 0 {}", h, h)).angularDistance(z90), 1e-12);
  EXPECT_LT(parsed(fmt::format("q,{},0,0,{}", h, h)).angularDistance(z90), 1e-12);
  EXPECT_LT(parsed(fmt::format("Q {}, 0,\t0 , {}\r", h, h)).angularDistance(z90), 1e-12);
  EXPECT_LT(parsed("q,+1,0,0,0").angularDistance(Eigen::Quaterniond::Identity()), 1e-15);
  // w first: "Q 0 1 0 0" is a half turn about x, not the identity.
  EXPECT_NEAR(parsed("Q 0 1 0 0").angularDistance(Eigen::Quaterniond::Identity()), kPi, 1e-12);
  // Within 1 ± 0.05: normalised; outside: refused, not fixed.
  const Eigen::Quaterniond scaled = parsed("Q 1.04 0 0 0");
  EXPECT_NEAR(scaled.norm(), 1.0, 1e-15);
  EXPECT_NEAR(scaled.w(), 1.0, 1e-15);
  EXPECT_NE(error_of("Q 1.06 0 0 0").find("expected a unit quaternion (norm 1 ± 0.05), got norm 1.06"), std::string::npos);
  EXPECT_NE(error_of("Q 0 0 0 0").find("got norm 0"), std::string::npos);
}

TEST(ImuLine, BadLinesSayWhatWasExpectedAndWhatCame) {
  const auto has = [](const std::string& line, const std::string& part) {
    const std::string e = error_of(line);
    EXPECT_NE(e.find(part), std::string::npos) << line << " -> " << e;
  };
  has("!ANG:1.0,2.0", "expected 3 comma-separated angles in degrees (roll,pitch,yaw), got 2 in '!ANG:1.0,2.0'");
  has("!ANG:", "expected 3 comma-separated angles");
  has("!ANG:1,2,", "yaw: expected a decimal number, got an empty field");
  has("!ANG:12.5,abc,3", "pitch: expected a decimal number, got 'abc'");
  has("!ANG:nan,0,0", "roll: expected a finite number, got 'nan'");
  has("!ANG:0,0,-inf", "yaw: expected a finite number, got '-inf'");
  has("!ANG:1e999,0,0", "roll: expected a finite number, got '1e999' (out of double range)");
  has("!ANG:0,95,0", "pitch: expected -90..90 degrees, got 95");
  has("!ANG:0,0,181", "yaw: expected -180..180 degrees, got 181");
  has("!ANG:0x10,0,0", "roll: expected a decimal number, got '0x10'");
  has("Q 1 0 0", "expected 4 numbers (w x y z), got 3");
  has("Q", "expected 4 numbers (w x y z), got 0");
  has("Q 1 0 0 0 0", "expected 4 numbers (w x y z), got more");
  has("q,,1,0,0,0", "got an empty field");
  has("q,1,0,0,0,", "expected a number after the last comma");
  has("Q 1 x 0 0", "x: expected a decimal number, got 'x'");
  has("Q inf 0 0 0", "w: expected a finite number, got 'inf'");
  // Bytes that are not text are quoted escaped, so the message prints.
  has(std::string("!ANG:1,\x01\xff,3"), "pitch: expected a decimal number, got '\\x01\\xff'");
}

TEST(ImuLine, LineLengthLimit) {
  std::string at_limit = "!ANG:1,2,3,";
  at_limit += std::string(kMaxImuLineBytes - at_limit.size(), 'x');
  ASSERT_EQ(at_limit.size(), kMaxImuLineBytes);
  EXPECT_TRUE(parse_imu_line(at_limit).is_orientation());
  const std::string over = at_limit + "x";
  const std::string e = error_of(over);
  EXPECT_NE(e.find("IMU line too long: expected at most 256 bytes, got 257"), std::string::npos) << e;
  EXPECT_LT(e.size(), 200u);  // quoted as an excerpt, not whole
  // Even a line that would otherwise be ignored.
  EXPECT_TRUE(parse_imu_line(std::string(300, 'a')).is_error());
}

TEST(ImuLine, FirmwarePrecisionFormatting) {
  const Eigen::Quaterniond q = Eigen::AngleAxisd(rad(100.123), Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(rad(-20.456), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(rad(5.789), Eigen::Vector3d::UnitX());
  EXPECT_EQ(format_imu_ang_line(q, 2), "!ANG:5.79,-20.46,100.12");
  EXPECT_LT(parsed(format_imu_ang_line(q, 2)).angularDistance(q), rad(0.01));
}

// Seeded property: random rotations, written in each format at round-trip precision and parsed
// back, are the same rotation within 1e-9 rad.
TEST(ImuLineProperty, RandomRotationsRoundTripBothFormats) {
  std::mt19937_64 rng(20261218);
  std::normal_distribution<double> n(0.0, 1.0);
  double worst_ang = 0, worst_q = 0, worst_qc = 0;
  for (int i = 0; i < 5000; ++i) {
    const Eigen::Quaterniond q = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized();
    const std::string ang = format_imu_ang_line(q), quat = format_imu_quat_line(q), quat_c = format_imu_quat_line(q, true);
    ASSERT_LE(ang.size(), kMaxImuLineBytes);
    const ImuLineResult a = parse_imu_line(ang), b = parse_imu_line(quat), c = parse_imu_line(quat_c);
    ASSERT_TRUE(a.is_orientation() && b.is_orientation() && c.is_orientation()) << ang << " | " << quat << " | " << a.error << b.error << c.error;
    worst_ang = std::max(worst_ang, a.q_ref_device.angularDistance(q));
    worst_q = std::max(worst_q, b.q_ref_device.angularDistance(q));
    worst_qc = std::max(worst_qc, c.q_ref_device.angularDistance(q));
  }
  EXPECT_LT(worst_ang, 1e-9);
  EXPECT_LT(worst_q, 1e-9);
  EXPECT_LT(worst_qc, 1e-9);
}

// At and near ±90° pitch (gimbal lock: only yaw ∓ roll is defined) the "!ANG:" line must still
// write the same rotation.
TEST(ImuLineProperty, GimbalLockRoundTrips) {
  std::mt19937_64 rng(1712);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_int_distribution<int> exponent(0, 15);
  double worst = 0;
  for (int i = 0; i < 2000; ++i) {
    const double off = i % 2 == 0 ? 0.0 : std::pow(10.0, -exponent(rng));  // exactly at, or 1e-15..1 rad from, the lock
    const double pitch = (i % 4 < 2 ? 1 : -1) * (kPi / 2 - off);
    const Eigen::Quaterniond q = Eigen::AngleAxisd(angle(rng), Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                                 Eigen::AngleAxisd(angle(rng), Eigen::Vector3d::UnitX());
    const ImuLineResult r = parse_imu_line(format_imu_ang_line(q));
    ASSERT_TRUE(r.is_orientation()) << format_imu_ang_line(q) << ": " << r.error;
    worst = std::max(worst, r.q_ref_device.angularDistance(q));
  }
  EXPECT_LT(worst, 1e-9);
}
