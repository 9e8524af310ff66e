// The bus-servo leader (bus_leader.hpp) against the servo emulator on a real pty
// (tests/support/emulated_bus.hpp), Feetech STS3215 and Dynamixel XL430-W250: servos moved by
// hand (BusEmulator::set_present_position, honoured only with torque off) read back exactly,
// checked against the calibration's own formula and against LeRobot's degrees computed here;
// Torque_Enable read back 0 from every emulated servo after start (it was 1 before); >= 100
// samples/s over >= 1 s; a servo that falls silent is a device_error naming it and never a
// half-updated sample; ids that do not answer at start are a refusal naming them. Last, the same
// through telearm-bussim's --control-pty, the way a test drives `telearm run --leader bussim`.
// Every wait is on a condition with a deadline.
#include "telearm/input/bus_leader.hpp"
#include "telearm/link/simulated_arm.hpp"

#include "emulated_bus.hpp"

#include <fcntl.h>
#include <poll.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <random>
#include <string>
#include <vector>

namespace telearm::input {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

// Records what the device hands over; tests wait on it with deadlines.
class RecordingSink final : public Sink {
 public:
  struct Stamped {
    Clock::time_point at;
    JointSample s;
  };
  void joints(const JointSample& s) noexcept override {
    {
      std::lock_guard lock(mu_);
      samples_.push_back({Clock::now(), s});
    }
    cv_.notify_all();
  }
  void orientation(const OrientationSample&) noexcept override {
    std::lock_guard lock(mu_);
    ++orientations_;
  }
  void device_error(std::string_view what) noexcept override {
    {
      std::lock_guard lock(mu_);
      errors_.emplace_back(what);
    }
    cv_.notify_all();
  }
  // Waits until pred(samples, errors) holds; false at the deadline.
  template <class Pred>
  bool wait(Pred pred, std::chrono::milliseconds timeout) {
    std::unique_lock lock(mu_);
    return cv_.wait_for(lock, timeout, [&] { return pred(samples_, errors_); });
  }
  std::vector<Stamped> samples() const {
    std::lock_guard lock(mu_);
    return samples_;
  }
  std::vector<std::string> errors() const {
    std::lock_guard lock(mu_);
    return errors_;
  }
  int orientations() const {
    std::lock_guard lock(mu_);
    return orientations_;
  }

 private:
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::vector<Stamped> samples_;
  std::vector<std::string> errors_;
  int orientations_ = 0;
};

using Samples = std::vector<RecordingSink::Stamped>;
using Errors = std::vector<std::string>;

struct Case {
  const char* name;
  bus::Protocol protocol;
  const char* model;
};
void PrintTo(const Case& c, std::ostream* os) { *os << c.name; }

// A LeRobot leader calibration for an SO-101-like arm (numbers of the kind its homing gives).
// Homing offsets small enough for Feetech's +-2047.
json leader_file() {
  return json::parse(R"({
    "shoulder_pan":  {"id": 1, "drive_mode": 0, "homing_offset": -1234, "range_min": 800,  "range_max": 3300},
    "shoulder_lift": {"id": 2, "drive_mode": 0, "homing_offset": 512,   "range_min": 900,  "range_max": 3200},
    "elbow_flex":    {"id": 3, "drive_mode": 1, "homing_offset": 37,    "range_min": 850,  "range_max": 3050},
    "wrist_flex":    {"id": 4, "drive_mode": 0, "homing_offset": -900,  "range_min": 870,  "range_max": 3150},
    "wrist_roll":    {"id": 5, "drive_mode": 0, "homing_offset": 1500,  "range_min": 0,    "range_max": 4095},
    "gripper":       {"id": 6, "drive_mode": 0, "homing_offset": 1024,  "range_min": 2020, "range_max": 3400}
  })");
}

// LeRobot's own reading, written from its definition (motors_bus.py): degrees (present - mid) *
// 360 / 4095 with mid the middle of the range, negated for drive_mode 1; the gripper 0..100 %
// of its range. In rad and 0..1.
double lerobot_rad(const json& m, double present) {
  const double mid = (m["range_min"].get<double>() + m["range_max"].get<double>()) / 2;
  const double deg = (present - mid) * 360.0 / 4095.0;
  return (m["drive_mode"].get<int>() == 1 ? -deg : deg) * M_PI / 180.0;
}
double lerobot_gripper(const json& m, double present) {
  const double lo = m["range_min"], hi = m["range_max"];
  const double pct = std::clamp((present - lo) / (hi - lo), 0.0, 1.0) * 100.0;
  return (m["drive_mode"].get<int>() == 1 ? 100.0 - pct : pct) / 100.0;
}
const char* const kNames[] = {"shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"};

bus::EmulatorOptions emulator_options(const Case& c, std::vector<std::uint8_t> ids = {1, 2, 3, 4, 5, 6}) {
  bus::EmulatorOptions o;
  o.protocol = c.protocol;
  o.model = c.model;
  o.ids = std::move(ids);
  o.seed = 11;
  return o;
}

BusLeaderOptions leader_options(const Case& c) {
  BusLeaderOptions o;
  o.protocol = c.protocol;
  // Generous for correctness tests on a busy machine (the rate test keeps the defaults).
  o.reply_timeout = 100ms;
  return o;
}

// Ticks per servo that match a whole sample exactly: every joint and the gripper equal to what
// `expect` gives for `ticks`.
bool sample_is(const JointSample& s, const std::vector<double>& q, double grip) {
  if (s.count != 5 || !s.has_gripper) return false;
  for (int i = 0; i < 5; ++i)
    if (std::abs(s.q[static_cast<std::size_t>(i)] - q[static_cast<std::size_t>(i)]) > 1e-12) return false;
  return std::abs(s.gripper_open - grip) <= 1e-12;
}

class BusLeaderTest : public ::testing::TestWithParam<Case> {};

// With the servos' Homing_Offset as the file has it (what LeRobot's calibration wrote into them),
// and, for half of them, different (a servo whose offset was changed since): the leader reads in
// the file's frame all the same, without writing EEPROM.
TEST_P(BusLeaderTest, PositionsSetByHandReadBackExactlyThroughTheLerobotCalibration) {
  const Case& c = GetParam();
  testing::EmulatedBus rig(emulator_options(c));
  const json file = leader_file();
  const int servo_offset_delta[] = {0, 0, 0, 25, -40, 7};  // servo's offset minus the file's
  for (std::uint8_t id = 1; id <= 6; ++id) {
    const int off = file[kNames[id - 1]]["homing_offset"].get<int>() + servo_offset_delta[id - 1];
    rig.emulator.poke(id, "Homing_Offset", off);
    rig.emulator.poke(id, "Torque_Enable", 1);  // start() must switch it off
  }
  BusLeaderOptions o = leader_options(c);
  o.calibration = parse_leader_calibration(file, "leader.json");
  RecordingSink sink;  // outlives the device, whose thread calls it
  auto leader = make_bus_leader(rig.pty, o);
  leader->start(sink);
  for (std::uint8_t id = 1; id <= 6; ++id) EXPECT_EQ(rig.emulator.get(id, "Torque_Enable"), 0) << "servo " << int(id);
  EXPECT_NE(leader->describe().find(rig.pty), std::string::npos) << leader->describe();

  std::mt19937 rng(23);
  for (int round = 0; round < 5; ++round) {
    std::vector<double> q(5), q_lerobot(5);
    double grip = 0, grip_lerobot = 0;
    for (std::uint8_t id = 1; id <= 6; ++id) {
      const json& m = file[kNames[id - 1]];
      // A hand position inside the calibrated range, in the register (servo's) frame.
      std::uniform_int_distribution<int> in_range(m["range_min"].get<int>(), m["range_max"].get<int>());
      const int file_ticks = in_range(rng);
      // Feetech: Present = Actual - Offset, so a servo offset d larger reads d lower; Dynamixel:
      // Present = Actual + Offset, d higher. The register reading for the file's tick:
      const int d = servo_offset_delta[id - 1];
      const int reg = c.protocol == bus::Protocol::feetech ? file_ticks - d : file_ticks + d;
      rig.emulator.set_present_position(id, reg);
      const LeaderMotor& lm = *o.calibration->find(id);
      if (id <= 5) {
        q[id - 1] = leader_joint_rad(lm, file_ticks);
        q_lerobot[id - 1] = lerobot_rad(m, file_ticks);
      } else {
        grip = leader_gripper_open(lm, file_ticks);
        grip_lerobot = lerobot_gripper(m, file_ticks);
      }
    }
    const auto since = sink.samples().size();
    ASSERT_TRUE(sink.wait([&](const Samples& s, const Errors&) { return s.size() > since && sample_is(s.back().s, q, grip); }, 5s))
        << "round " << round << ": last errors: " << (sink.errors().empty() ? "none" : sink.errors().back());
    const JointSample got = sink.samples().back().s;
    for (int i = 0; i < 5; ++i) EXPECT_NEAR(got.q[static_cast<std::size_t>(i)], q_lerobot[static_cast<std::size_t>(i)], 1e-12) << i;
    EXPECT_NEAR(got.gripper_open, grip_lerobot, 1e-12);
  }
  // A servo with torque on is not moved by hand (the emulator's rule the tests rely on).
  rig.emulator.poke(2, "Torque_Enable", 1);
  EXPECT_THROW(rig.emulator.set_present_position(2, 1000), std::invalid_argument);
  leader->stop();
  leader->stop();  // idempotent
  const DeviceStats st = leader->stats();
  EXPECT_FALSE(st.connected);
  EXPECT_GT(st.samples, 0u);
  EXPECT_EQ(sink.orientations(), 0);
}

// Without a calibration file: tick 2048 is 0 rad, 4096 a turn, in each servo's own frame.
TEST_P(BusLeaderTest, WithoutCalibrationTick2048IsZero) {
  const Case& c = GetParam();
  testing::EmulatedBus rig(emulator_options(c));
  RecordingSink sink;  // outlives the device, whose thread calls it
  auto leader = make_bus_leader(rig.pty, leader_options(c));
  leader->start(sink);
  const int ticks[] = {2048, 3072, 1024, 2048 + 512, 100};
  for (std::uint8_t id = 1; id <= 5; ++id) rig.emulator.set_present_position(id, ticks[id - 1]);
  rig.emulator.set_present_position(6, 2048);
  const std::vector<double> q = {0, M_PI / 2, -M_PI / 2, M_PI / 4, -1948 * 2 * M_PI / 4096};
  ASSERT_TRUE(sink.wait([&](const Samples& s, const Errors&) {
    if (s.empty()) return false;
    const JointSample& x = s.back().s;
    for (int i = 0; i < 5; ++i)
      if (std::abs(x.q[static_cast<std::size_t>(i)] - q[static_cast<std::size_t>(i)]) > 1e-12) return false;
    return std::abs(x.gripper_open - 0.5) < 1e-12;
  }, 5s));
}

// The best rate over any window of >= 1 s in `s`: {samples/s, window s}.
std::pair<double, double> best_window(const Samples& s) {
  std::pair<double, double> best{0, 0};
  std::size_t j = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    while (j < s.size() && s[j].at - s[i].at < 1s) ++j;
    if (j == s.size()) break;
    const double secs = std::chrono::duration<double>(s[j].at - s[i].at).count();
    const double rate = static_cast<double>(j - i) / secs;
    if (rate > best.first) best = {rate, secs};
  }
  return best;
}

// At the defaults (200 Hz, 10 ms reply timeout), with the servos' Return_Delay_Time 0 as
// LeRobot's setup leaves them. The machine running the suites is shared (other builds, a CI
// run), so the rate is the best over any >= 1 s window within up to 15 s, not a fixed second
// that a scheduler stall may fall into; both figures are printed.
TEST_P(BusLeaderTest, ReadsAtLeast100SamplesPerSecondOverASecond) {
  const Case& c = GetParam();
  testing::EmulatedBus rig(emulator_options(c));
  for (std::uint8_t id = 1; id <= 6; ++id) rig.emulator.poke(id, "Return_Delay_Time", 0);
  BusLeaderOptions o;
  o.protocol = c.protocol;
  RecordingSink sink;  // outlives the device, whose thread calls it
  auto leader = make_bus_leader(rig.pty, o);
  leader->start(sink);
  const bool reached = sink.wait([](const Samples& s, const Errors&) { return best_window(s).first >= 100.0; }, 15s);
  const Samples s = sink.samples();
  leader->stop();
  ASSERT_GE(s.size(), 2u);
  const auto [rate, window] = best_window(s);
  const double seconds = std::chrono::duration<double>(s.back().at - s.front().at).count();
  std::printf("bus leader %s: best %.1f samples/s over a %.2f s window; %.1f samples/s over all %.2f s (%zu samples, %zu device errors)\n",
              c.name, rate, window, static_cast<double>(s.size() - 1) / seconds, seconds, s.size(), sink.errors().size());
  if (!sink.errors().empty()) std::printf("  first device error: %s\n", sink.errors().front().c_str());
  RecordProperty("samples_per_s", std::to_string(rate));
  EXPECT_TRUE(reached);
  EXPECT_GE(window, 1.0);
  EXPECT_GE(rate, 100.0);
  // The device's own counter: one a sample, none skipped.
  for (std::size_t i = 1; i < s.size(); ++i) ASSERT_EQ(s[i].s.device_seq, s[i - 1].s.device_seq + 1) << i;
}

// Positions A, then servo 3 falls silent, the arm moves to B, servo 3 answers again: errors name
// servo id 3, no sample arrives while it is silent, and every sample is wholly the start, A or B
// (a half-updated one would show B's other joints with A's servo 3).
TEST_P(BusLeaderTest, SilentServoIsADeviceErrorNamingItAndNoHalfUpdatedSample) {
  const Case& c = GetParam();
  testing::EmulatedBus rig(emulator_options(c));
  RecordingSink sink;  // outlives the device, whose thread calls it
  auto leader = make_bus_leader(rig.pty, leader_options(c));
  leader->start(sink);
  const auto set = [&](int base) {
    std::vector<double> q;
    for (std::uint8_t id = 1; id <= 6; ++id) {
      rig.emulator.set_present_position(id, base + 10 * id);
      if (id <= 5) q.push_back(default_joint_rad(base + 10 * id));
    }
    return q;
  };
  const std::vector<double> qa = set(1500);
  const double ga = default_gripper_open(1560);
  ASSERT_TRUE(sink.wait([&](const Samples& s, const Errors&) { return !s.empty() && sample_is(s.back().s, qa, ga); }, 5s));

  bus::EmulatorOptions faults;
  faults.silent_id = 3;
  rig.emulator.set_faults(faults);
  ASSERT_TRUE(sink.wait([](const Samples&, const Errors& e) { return !e.empty(); }, 5s));
  const std::string first = sink.errors().front();
  EXPECT_NE(first.find("servo id 3 (joint 3)"), std::string::npos) << first;
  EXPECT_NE(first.find("sample dropped"), std::string::npos) << first;
  EXPECT_EQ(first.find("servo id 1 "), std::string::npos) << first;  // only the silent one is named
  // Let any sample read before the silence land, then none may follow.
  ASSERT_TRUE(sink.wait([](const Samples&, const Errors& e) { return e.size() >= 2; }, 5s));
  const std::size_t during = sink.samples().size();
  const std::vector<double> qb = set(2500);
  const double gb = default_gripper_open(2560);
  ASSERT_TRUE(sink.wait([](const Samples&, const Errors& e) { return e.size() >= 8; }, 10s));
  EXPECT_EQ(sink.samples().size(), during) << "samples went out while servo 3 was silent";
  EXPECT_GE(leader->stats().errors, 8u);
  EXPECT_NE(leader->stats().last_error.find("servo id 3"), std::string::npos);

  rig.emulator.set_faults(bus::EmulatorOptions{});
  ASSERT_TRUE(sink.wait([&](const Samples& s, const Errors&) { return !s.empty() && sample_is(s.back().s, qb, gb); }, 5s));
  // From the first whole A on (before it, A was being set one servo at a time).
  const Samples all = sink.samples();
  auto it = std::find_if(all.begin(), all.end(), [&](const RecordingSink::Stamped& x) { return sample_is(x.s, qa, ga); });
  ASSERT_NE(it, all.end());
  for (; it != all.end(); ++it)
    EXPECT_TRUE(sample_is(it->s, qa, ga) || sample_is(it->s, qb, gb))
        << "a sample mixing positions: seq " << it->s.device_seq << " q[2] " << it->s.q[2];
}

TEST_P(BusLeaderTest, MissingIdsAtStartAreARefusalNamingThem) {
  const Case& c = GetParam();
  testing::EmulatedBus rig(emulator_options(c, {1, 2, 4, 5}));
  BusLeaderOptions o = leader_options(c);
  o.start_timeout = 300ms;  // one round of PINGs: 100 ms reply timeout, a retry, two servos missing
  RecordingSink sink;  // outlives the device, whose thread calls it
  auto leader = make_bus_leader(rig.pty, o);
  try {
    leader->start(sink);
    FAIL() << "started with servos 3 and 6 missing";
  } catch (const std::runtime_error& e) {
    const std::string why = e.what();
    EXPECT_NE(why.find("2 of 6 servos did not answer PING"), std::string::npos) << why;
    EXPECT_NE(why.find("servo id 3 (joint 3)"), std::string::npos) << why;
    EXPECT_NE(why.find("servo id 6 (gripper)"), std::string::npos) << why;
    EXPECT_NE(why.find("answered: 1, 2, 4, 5"), std::string::npos) << why;
    EXPECT_NE(why.find(rig.pty), std::string::npos) << why;
  }
  EXPECT_FALSE(leader->stats().connected);
  EXPECT_TRUE(sink.samples().empty());
  // A port that does not exist: refused naming it.
  auto nowhere = make_bus_leader("/nonexistent/ttyUSB9", o);
  try {
    nowhere->start(sink);
    FAIL() << "started on a missing port";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/ttyUSB9"), std::string::npos) << e.what();
  }
}

// The adapter unplugged (the emulator's pty master closed under the leader): a device_error
// saying the bus went away, not connected, and stop() still returns.
TEST_P(BusLeaderTest, ALostBusIsADeviceErrorAndStopStillReturns) {
  const Case& c = GetParam();
  auto rig = std::make_unique<testing::EmulatedBus>(emulator_options(c));
  RecordingSink sink;  // outlives the device, whose thread calls it
  auto leader = make_bus_leader(rig->pty, leader_options(c));
  leader->start(sink);
  ASSERT_TRUE(sink.wait([](const Samples& s, const Errors&) { return !s.empty(); }, 5s));
  EXPECT_TRUE(leader->stats().connected);
  rig.reset();
  ASSERT_TRUE(sink.wait([](const Samples&, const Errors& e) {
    return std::any_of(e.begin(), e.end(), [](const std::string& x) { return x.find("the bus went away") != std::string::npos; });
  }, 5s)) << (sink.errors().empty() ? "no errors" : sink.errors().back());
  EXPECT_FALSE(leader->stats().connected);
  leader->stop();
}

INSTANTIATE_TEST_SUITE_P(Protocols, BusLeaderTest,
                         ::testing::Values(Case{"feetech", bus::Protocol::feetech, "sts3215"},
                                           Case{"dynamixel", bus::Protocol::dynamixel, "xl430-w250"}),
                         [](const ::testing::TestParamInfo<Case>& p) { return std::string(p.param.name); });

// One line to telearm-bussim's control pty, one line back (deadline: 5 s).
std::string control(int fd, const std::string& line) {
  const std::string out = line + "\n";
  if (::write(fd, out.data(), out.size()) != static_cast<ssize_t>(out.size())) return "(write failed)";
  std::string got;
  const auto deadline = Clock::now() + 5s;
  while (got.find('\n') == std::string::npos && Clock::now() < deadline) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 50) > 0) {
      char buf[256];
      const ssize_t n = ::read(fd, buf, sizeof buf);
      if (n > 0) got.append(buf, static_cast<std::size_t>(n));
    }
  }
  if (const auto nl = got.find('\n'); nl != std::string::npos) got.resize(nl);
  return got;
}

// telearm-bussim --control-pty: what a test of `telearm run --leader bussim` uses, since that
// command starts the emulator itself.
TEST(BusLeaderBussim, ControlPtyMovesServosByHandAndReadsTorqueBack) {
  const std::string link = ::testing::TempDir() + "bus_leader_control_" + std::to_string(::getpid());
  link::SimulatorProcessOptions so;
  so.exe = TELEARM_BUSSIM_EXE;
  so.args = {"--protocol", "dynamixel", "--ids", "1,2,3,4,5,6", "--control-pty", link, "--exit-on-stdin-eof"};
  so.ready_timeout = 5000ms;
  link::SimulatedArm sim(so);
  ASSERT_TRUE(std::filesystem::is_symlink(link)) << link;
  const int fd = ::open(link.c_str(), O_RDWR | O_NOCTTY);
  ASSERT_GE(fd, 0) << link;
  EXPECT_EQ(control(fd, "get 1 Torque_Enable"), "ok 0");
  EXPECT_EQ(control(fd, "pos 1 1000"), "ok");
  BusLeaderOptions o;
  o.protocol = bus::Protocol::dynamixel;
  o.reply_timeout = 100ms;
  RecordingSink sink;  // outlives the device, whose thread calls it
  auto leader = make_bus_leader(sim.pty(), o);
  leader->start(sink);
  for (int id = 1; id <= 6; ++id) EXPECT_EQ(control(fd, "get " + std::to_string(id) + " Torque_Enable"), "ok 0") << id;
  for (int id = 2; id <= 6; ++id) EXPECT_EQ(control(fd, "pos " + std::to_string(id) + " " + std::to_string(2048 + 100 * id)), "ok");
  std::vector<double> q = {default_joint_rad(1000)};
  for (int id = 2; id <= 5; ++id) q.push_back(default_joint_rad(2048 + 100 * id));
  EXPECT_TRUE(sink.wait([&](const Samples& s, const Errors&) { return !s.empty() && sample_is(s.back().s, q, default_gripper_open(2648)); }, 5s));
  EXPECT_EQ(control(fd, "get 4 Present_Position"), "ok 2448");
  // Bad commands are answered, not ignored.
  EXPECT_EQ(control(fd, "pos 9 100").rfind("error: bus emulator: no servo with id 9", 0), 0u);
  EXPECT_EQ(control(fd, "jump 1").rfind("error: command 'jump 1' (expected: pos ID TICKS | get ID REGISTER)", 0), 0u);
  leader->stop();
  ::close(fd);
}

}  // namespace
}  // namespace telearm::input
