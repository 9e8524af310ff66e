// The real SerialImu (src/telearm/input/serial_imu.hpp) against telearm-imu-sim
// (tests/tools/imu_sim) on a real pty: the orientations match the simulator's script (rebuilt
// here from Eigen AngleAxis products, within 0.1°), arrive at its rate, garbage lines are counted
// one for one without stopping the stream, and killing the simulator gives connected = false and
// a device_error, with the reopen attempts sleeping rather than spinning. Every wait is on a
// condition with a deadline.
#include <signal.h>
#include <time.h>

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <condition_variable>
#include <filesystem>
#include <mutex>
#include <numbers>
#include <string>
#include <vector>

#include "cli/process_helpers.hpp"
#include "telearm/input/serial_imu.hpp"

using namespace telearm::input;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

namespace {

double rad(double deg) { return deg * std::numbers::pi / 180.0; }

// Records what the device hands over; tests wait on it with deadlines.
class RecordingSink final : public Sink {
 public:
  struct Sample {
    Eigen::Quaterniond q;
    bool deadman;
    Clock::time_point at;
  };
  void joints(const JointSample&) noexcept override {
    const std::lock_guard lock(mutex_);
    ++joint_samples_;
    cv_.notify_all();
  }
  void orientation(const OrientationSample& s) noexcept override {
    const std::lock_guard lock(mutex_);
    samples_.push_back({s.q_ref_device, s.deadman, Clock::now()});
    cv_.notify_all();
  }
  void device_error(std::string_view what) noexcept override {
    const std::lock_guard lock(mutex_);
    errors_.emplace_back(what);
    cv_.notify_all();
  }
  template <class Pred>
  bool wait(std::chrono::milliseconds deadline, Pred pred) {
    std::unique_lock lock(mutex_);
    return cv_.wait_for(lock, deadline, [&] { return pred(samples_, errors_); });
  }
  std::vector<Sample> samples() const {
    const std::lock_guard lock(mutex_);
    return samples_;
  }
  std::vector<std::string> errors() const {
    const std::lock_guard lock(mutex_);
    return errors_;
  }
  int joint_samples() const {
    const std::lock_guard lock(mutex_);
    return joint_samples_;
  }

 private:
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<Sample> samples_;
  std::vector<std::string> errors_;
  int joint_samples_ = 0;
};

using Samples = std::vector<RecordingSink::Sample>;
using Errors = std::vector<std::string>;

// telearm-imu-sim as a child process; its first stdout line is the pty path.
struct Sim {
  explicit Sim(const std::string& args)
      : log(std::filesystem::temp_directory_path() / ("imu_sim_" + std::to_string(::getpid()) + "_" + std::to_string(serial++) + ".log")),
        process(std::string(TELEARM_IMU_SIM_EXE) + " " + args, log.string()) {
    path = process.read_line(10s);
    if (path.rfind("/dev/", 0) != 0) throw std::runtime_error("telearm-imu-sim printed no pty path, got '" + path + "'");
  }
  ~Sim() {
    process.stop();
    std::error_code ec;
    std::filesystem::remove(log, ec);
  }
  static inline int serial = 0;
  std::filesystem::path log;
  telearm::testing::Background process;
  std::string path;
};

// The simulator's script (tests/tools/imu_sim/main.cpp) for line k, built independently here.
struct Script {
  double rate_hz, yaw_deg_s, pitch_deg, roll_deg;
  Eigen::Quaterniond at(long long k) const {
    const double yaw = yaw_deg_s * static_cast<double>(k) / rate_hz;
    return Eigen::Quaterniond(Eigen::AngleAxisd(rad(yaw), Eigen::Vector3d::UnitZ()) *
                              Eigen::AngleAxisd(rad(pitch_deg), Eigen::Vector3d::UnitY()) *
                              Eigen::AngleAxisd(rad(roll_deg), Eigen::Vector3d::UnitX()));
  }
  // The first line the device read is unknown (the port is flushed on open): find it from the
  // first sample, within one period of the yaw (the motion repeats every 360° of yaw).
  long long index_of(const Eigen::Quaterniond& q) const {
    const long long period = std::llround(360.0 * rate_hz / std::abs(yaw_deg_s));
    long long best = 0;
    double best_d = 1e9;
    for (long long k = 0; k < period; ++k) {
      const double d = at(k).angularDistance(q);
      if (d < best_d) best_d = d, best = k;
    }
    return best;
  }
};

// Every sample is the script's next line after the previous one's, within 0.1°.
void expect_follows_script(const Samples& s, const Script& script) {
  ASSERT_FALSE(s.empty());
  const long long k0 = script.index_of(s[0].q);
  double worst_deg = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const double d = s[i].q.angularDistance(script.at(k0 + static_cast<long long>(i))) * 180.0 / std::numbers::pi;
    worst_deg = std::max(worst_deg, d);
    ASSERT_LT(d, 0.1) << "sample " << i << " (script line " << k0 + static_cast<long long>(i) << ") is " << d << "° off";
    EXPECT_TRUE(s[i].deadman);
  }
  EXPECT_LT(worst_deg, 0.1);
}

double cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}

}  // namespace

TEST(SerialImuPty, FirmwareAngLinesFollowTheScriptAtItsRate) {
  const Script script{50, 30, 10, -20};
  Sim sim("--format ang --rate-hz 50 --yaw-deg-s 30 --pitch-deg 10 --roll-deg -20 --decimals 2");
  auto imu = make_serial_imu(sim.path, 115200);
  EXPECT_NE(imu->describe().find(sim.path), std::string::npos);
  RecordingSink sink;
  imu->start(sink);
  ASSERT_TRUE(sink.wait(30s, [](const Samples& s, const Errors&) { return s.size() >= 70; }))
      << sink.samples().size() << " samples";
  imu->stop();
  const Samples s = sink.samples();
  expect_follows_script(s, script);
  // The rate: 50 intervals at 50 Hz are 1 s (the simulator writes on an absolute schedule, so
  // only the two end points' delivery latency can move this).
  const double span_s = std::chrono::duration<double>(s[60].at - s[10].at).count();
  EXPECT_GT(span_s, 0.8);
  EXPECT_LT(span_s, 1.25);
  const DeviceStats st = imu->stats();
  EXPECT_EQ(st.samples, s.size());
  EXPECT_EQ(st.errors, 0u) << st.last_error;
  EXPECT_TRUE(sink.errors().empty());
  EXPECT_EQ(sink.joint_samples(), 0);
  EXPECT_FALSE(st.connected);  // stopped
}

TEST(SerialImuPty, GarbageIsCountedOneForOneAndTheStreamGoesOn) {
  const Script script{100, -45, 0, 30};
  // One bad line after every 5 good ones, the firmware banner (ignored, not an error) after every 7.
  Sim sim("--format quat-comma --rate-hz 100 --yaw-deg-s -45 --roll-deg 30 --garbage-every 5 --banner-every 7");
  SerialImuOptions o;
  o.path = sim.path;
  o.error_report_interval = 500ms;
  SerialImu imu(o);
  RecordingSink sink;
  imu.start(sink);
  ASSERT_TRUE(sink.wait(30s, [](const Samples& s, const Errors&) { return s.size() >= 150; }));
  imu.stop();
  const Samples s = sink.samples();
  expect_follows_script(s, script);  // no good line lost or displaced by the bad ones
  const DeviceStats st = imu.stats();
  EXPECT_EQ(st.samples, s.size());
  // The stream was read from some line on: one bad line per five good ones, give or take the two ends.
  const auto expected_errors = static_cast<double>(st.samples) / 5.0;
  EXPECT_NEAR(static_cast<double>(st.errors), expected_errors, 1.5) << st.samples << " samples";
  EXPECT_NE(st.last_error.find("Q line: "), std::string::npos) << st.last_error;
  EXPECT_NE(st.last_error.find("expected"), std::string::npos) << st.last_error;
  // Reported at most once every 500 ms (the first at once): far fewer texts than bad lines.
  const Errors reported = sink.errors();
  ASSERT_FALSE(reported.empty());
  const double run_s = std::chrono::duration<double>(s.back().at - s.front().at).count();
  EXPECT_LE(static_cast<double>(reported.size()), run_s / 0.5 + 2);
  EXPECT_LT(reported.size(), st.errors);
  EXPECT_NE(reported[0].find("serial IMU on " + sim.path + ": Q line: "), std::string::npos) << reported[0];
  bool summarised = false;
  for (const auto& r : reported) summarised |= r.find("more bad lines since the last report") != std::string::npos;
  EXPECT_TRUE(summarised || reported.size() == 1);
}

TEST(SerialImuPty, SimulatorKilledMeansDisconnectedAndReported) {
  Sim sim("--format quat --rate-hz 50 --yaw-deg-s 10");
  SerialImuOptions o;
  o.path = sim.path;
  o.reopen_interval = 50ms;  // many reopen attempts in the window below
  SerialImu imu(o);
  RecordingSink sink;
  imu.start(sink);
  ASSERT_TRUE(sink.wait(20s, [](const Samples& s, const Errors&) { return s.size() >= 5; }));
  EXPECT_TRUE(imu.stats().connected);
  ASSERT_EQ(::kill(sim.process.pid(), SIGKILL), 0);
  ASSERT_TRUE(sink.wait(10s, [](const Samples&, const Errors& e) { return !e.empty(); }));
  const Errors e = sink.errors();
  EXPECT_NE(e[0].find("serial IMU on " + sim.path + ": expected orientation lines, got the port gone"), std::string::npos) << e[0];
  const DeviceStats st = imu.stats();
  EXPECT_FALSE(st.connected);  // set before the report is sent
  EXPECT_GE(st.errors, 1u);
  EXPECT_EQ(st.last_error, e[0]);
  // Gone for good: a pty is not reopened (its number goes to the next program that opens one,
  // e.g. a parallel test's), so the reader sleeps until stop(). This process uses almost no CPU
  // meanwhile; a spinning reader would use the whole window. (A measured window, not a wait.)
  EXPECT_NE(e[0].find("a pty is not reopened"), std::string::npos) << e[0];
  const double cpu0 = cpu_seconds();
  const auto t0 = Clock::now();
  sink.wait(1500ms, [](const Samples&, const Errors&) { return false; });
  const double wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  EXPECT_LT(cpu_seconds() - cpu0, 0.25 * wall_s);
  EXPECT_EQ(sink.errors().size(), 1u);  // the loss is reported once, the retries are not errors
  imu.stop();
  imu.stop();  // idempotent
}

TEST(SerialImu, MissingPortAndBadArgumentsAreRefusedClearly) {
  auto imu = make_serial_imu("/dev/telearm-no-such-imu", 115200);
  RecordingSink sink;
  try {
    imu->start(sink);
    FAIL() << "started on a missing port";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open serial device '/dev/telearm-no-such-imu'"), std::string::npos) << e.what();
  }
  imu->stop();
  EXPECT_FALSE(imu->stats().connected);
  EXPECT_THROW(make_serial_imu("", 115200), std::invalid_argument);
  try {
    make_serial_imu("/dev/ttyUSB1", 0);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("expected a positive baud rate (e.g. 115200), got 0"), std::string::npos) << e.what();
  }
}
