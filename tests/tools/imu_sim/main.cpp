// main.cpp — telearm-imu-sim: a serial IMU on a pty for tests and demos (docs/input-imu.md).
//
// stdout: exactly one line, the pty's slave path (`/dev/pts/N`), once it exists; open that path as
// the IMU's serial port (`--imu serial:/dev/pts/N`). Then it writes, on the pty, one orientation
// line every 1/rate seconds (on an absolute schedule, so a late line does not shift the rest)
// with Arduino's "\r\n" endings, of the scripted motion
//   line k (t = k / rate):  q = Rz(yaw0 + yaw_rate·t) · Ry(pitch(t)) · Rx(roll)
//   pitch(t) = clamp(pitch0 + pitch_rate·(t − t_cue)⁺, ±pitch_max)
// (t_cue = 0, or with --pitch-on-sigusr1 the moment SIGUSR1 came: a test tilts the IMU on cue) in the MinIMU-9 AHRS firmware's "!ANG:roll,pitch,yaw" form or as a "Q w x y z" / "q,w,x,y,z"
// line (src/telearm/input/imu_lines.hpp). --garbage-every N inserts one bad line after every N
// good ones (cycling through kinds the parser must refuse) without changing the motion's
// schedule; --banner-every N inserts the firmware's banner (a line to be ignored). Lines nobody
// reads are dropped when the pty's buffer is full (the master is non-blocking). Runs until
// SIGINT/SIGTERM or --count lines; stderr gets a summary at the end.
#include <fcntl.h>
#include <pty.h>
#include <signal.h>
#include <termios.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>
#include <thread>

#include "telearm/input/imu_lines.hpp"

namespace {

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }
volatile sig_atomic_t g_cue = 0;
void on_cue(int) { g_cue = 1; }

double rad(double deg) { return deg * std::numbers::pi / 180.0; }

// Bad lines of each format, in turn: each starts like an orientation line and must be refused.
constexpr std::array<const char*, 4> kBadAng{"!ANG:12.5,abc,3.0", "!ANG:1.0,2.0", "!ANG:nan,0,0", "!ANG:0,95.0,0"};
constexpr std::array<const char*, 4> kBadQuat{"Q 1 0 0", "Q 1 x 0 0", "Q 2 0 0 0", "Q inf 0 0 0"};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"telearm-imu-sim: a simulated serial IMU on a pty (docs/input-imu.md). The first stdout line is the pty's path."};
  std::string format = "ang";
  double rate_hz = 50, yaw_deg_s = 30, yaw0_deg = 0, pitch_deg = 0, roll_deg = 0, pitch_deg_s = 0, pitch_max_deg = 89;
  bool pitch_on_cue = false;
  int decimals = -1, garbage_every = 0, banner_every = 0;
  long long count = 0;
  app.add_option("--format", format, "ang (MinIMU-9 AHRS \"!ANG:r,p,y\"), quat (\"Q w x y z\") or quat-comma (\"q,w,x,y,z\")")
      ->check(CLI::IsMember({"ang", "quat", "quat-comma"}))
      ->capture_default_str();
  app.add_option("--rate-hz", rate_hz, "Lines per second")->check(CLI::Range(0.1, 1000.0))->capture_default_str();
  app.add_option("--yaw-deg-s", yaw_deg_s, "Yaw rate of the scripted motion, deg/s")->check(CLI::Range(-3600.0, 3600.0))->capture_default_str();
  app.add_option("--yaw0-deg", yaw0_deg, "Yaw at line 0, deg")->check(CLI::Range(-180.0, 180.0))->capture_default_str();
  app.add_option("--pitch-deg", pitch_deg, "Constant pitch, deg")->check(CLI::Range(-89.0, 89.0))->capture_default_str();
  app.add_option("--pitch-deg-s", pitch_deg_s, "Pitch rate from the cue on, deg/s (positive: nose up)")->check(CLI::Range(-3600.0, 3600.0))->capture_default_str();
  app.add_option("--pitch-max-deg", pitch_max_deg, "The pitch ramp stops at +-this, deg")->check(CLI::Range(0.0, 89.0))->capture_default_str();
  app.add_flag("--pitch-on-sigusr1", pitch_on_cue, "Start the pitch ramp when SIGUSR1 comes (default: at line 0)");
  app.add_option("--roll-deg", roll_deg, "Constant roll, deg")->check(CLI::Range(-180.0, 180.0))->capture_default_str();
  app.add_option("--decimals", decimals, "Digits after the point (the firmware prints 2; -1: round-trip precision)")
      ->check(CLI::Range(-1, 17))
      ->capture_default_str();
  app.add_option("--garbage-every", garbage_every, "One bad line after every N good ones (0: none)")->check(CLI::Range(0, 1000000));
  std::string garbage_line;
  app.add_option("--garbage-line", garbage_line, "The bad line to send (default: the built-in kinds in turn), e.g. markup a page must show as text");
  app.add_option("--banner-every", banner_every, "The firmware's banner line after every N good ones (0: none)")->check(CLI::Range(0, 1000000));
  app.add_option("--count", count, "Stop after this many good lines (0: run until SIGTERM)")->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);

  int master = -1, slave = -1;
  std::array<char, 256> name{};
  if (openpty(&master, &slave, name.data(), nullptr, nullptr) != 0) {
    std::perror("telearm-imu-sim: openpty");
    return 1;
  }
  // Raw, so the reader sees the bytes as written. The slave stays open here: writes to the master
  // then never fail for want of a reader, and the pty lives until this program ends (its end is
  // the hang-up a real unplugged adapter gives).
  termios tio{};
  tcgetattr(slave, &tio);
  cfmakeraw(&tio);
  tcsetattr(slave, TCSANOW, &tio);
  fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  signal(SIGUSR1, on_cue);
  signal(SIGPIPE, SIG_IGN);
  std::printf("%s\n", name.data());
  std::fflush(stdout);

  long long written = 0, dropped = 0, bad = 0, banners = 0;
  auto send = [&](const std::string& line) {
    const std::string bytes = line + "\r\n";
    const ssize_t n = ::write(master, bytes.data(), bytes.size());
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      ++dropped;  // nobody is reading: a real IMU's bytes would be lost on the wire too
    } else if (n < 0) {
      std::perror("telearm-imu-sim: write");
      g_stop = 1;
    }
  };
  double cue_s = -1;  // the first line's time after SIGUSR1 (--pitch-on-sigusr1)
  const auto start = std::chrono::steady_clock::now();
  const auto period = std::chrono::duration<double>(1.0 / rate_hz);
  for (long long k = 0; !g_stop && (count == 0 || k < count); ++k) {
    std::this_thread::sleep_until(start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(period * static_cast<double>(k)));
    if (g_stop) break;
    const double t_s = static_cast<double>(k) / rate_hz;
    if (pitch_on_cue && g_cue && cue_s < 0) cue_s = t_s;
    const double ramp_s = pitch_on_cue ? (cue_s < 0 ? 0 : t_s - cue_s) : t_s;
    const double pitch_now_deg = std::clamp(pitch_deg + pitch_deg_s * ramp_s, -pitch_max_deg, pitch_max_deg);
    const Eigen::Quaterniond q = Eigen::AngleAxisd(rad(yaw0_deg + yaw_deg_s * t_s), Eigen::Vector3d::UnitZ()) *
                                 Eigen::AngleAxisd(rad(pitch_now_deg), Eigen::Vector3d::UnitY()) *
                                 Eigen::AngleAxisd(rad(roll_deg), Eigen::Vector3d::UnitX());
    if (format == "ang")
      send(telearm::input::format_imu_ang_line(q, decimals));
    else
      send(telearm::input::format_imu_quat_line(q, format == "quat-comma", decimals));
    ++written;
    if (garbage_every > 0 && written % garbage_every == 0) {
      const auto i = static_cast<std::size_t>(bad++ % 4);
      send(!garbage_line.empty() ? garbage_line.c_str() : format == "ang" ? kBadAng[i] : kBadQuat[i]);
    }
    if (banner_every > 0 && written % banner_every == 0) {
      send("Pololu MinIMU-9 + Arduino AHRS");
      ++banners;
    }
  }
  std::fprintf(stderr, "telearm-imu-sim: %lld lines written (%lld dropped: no reader), %lld bad, %lld banners\n", written, dropped,
               bad, banners);
  ::close(master);
  ::close(slave);
  return 0;
}
