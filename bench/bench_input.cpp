// Input sources (issue 17; docs/input.md): from a device's sample to the frame on the wire.
//
//   input/to_frame_<source>_<rate>   a sample handed to the station as its device's thread does
//                                    (the leader's joints, the IMU's orientation through the hub's
//                                    sink; the phone's input_sample through handle(), as the
//                                    server's worker does) until the device ACKs the first
//                                    SET_TARGETS that carries the changed pulse (the sim backend:
//                                    the firmware's own logic on a socketpair, protocol v1);
//                                    counters p50/p99/max in ms; the browser's path is
//                                    station/input_to_frame_* (bench_station.cpp). A joint or
//                                    tool step starts at the servo's acceleration limit, so its
//                                    first 0.5 us pulse step comes a few cycles in; the leader's
//                                    gripper (to_frame_leader_gripper_*) moves the jaw at once,
//                                    as the browser bench's gripper does: the path's own latency
//   input/leader_to_pulse_simavr     both arms simulated: the simulated pots of our leader
//                                    firmware moved (telearm-avrsim's ADC pty answered "ok")
//                                    until the follower firmware in a second simavr reports a
//                                    changed servo pulse in its telemetry; p50/p99/max in ms
//
// Each sample lands at a seeded random phase of the control period, after the arm has settled.
#include <benchmark/benchmark.h>

#include "telearm/input/pot_leader.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/station/station.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <cmath>
#include <random>
#include <thread>
#include <vector>

namespace {

using namespace telearm;
using namespace std::chrono_literals;
using nlohmann::json;
using Clock = std::chrono::steady_clock;
constexpr double kDeg = M_PI / 180;

/// The bench's side of a device: start() keeps the station's sink, and the bench's thread calls
/// it as a device's reader thread would.
class HandDevice final : public input::InputDevice {
 public:
  std::string describe() const override { return "the benchmark's hand"; }
  void start(input::Sink& sink) override { sink_ = &sink; }
  void stop() noexcept override {}
  input::DeviceStats stats() const override { return {}; }
  input::Sink* sink_ = nullptr;
};

void report(benchmark::State& state, std::vector<double>& ms) {
  if (ms.empty()) return;
  std::sort(ms.begin(), ms.end());
  const auto at = [&](double p) { return ms[std::min(ms.size() - 1, static_cast<std::size_t>(p * static_cast<double>(ms.size())))]; };
  state.counters["p50_ms"] = at(0.5);
  state.counters["p99_ms"] = at(0.99);
  state.counters["max_ms"] = ms.back();
}

bool settled(station::Station& st, std::chrono::milliseconds timeout) {
  return st.wait_for([](const station::StationSnapshot& x) { return x.state == station::StationState::hold || x.state == station::StationState::armed; },
                     timeout);
}

/// Repeats the latest sample at the device's rate, as a streaming device does (a device source
/// goes stale without it); `now()` sends the latest at once.
class Streamer {
 public:
  Streamer(std::function<void(double)> send, double rate_hz) : send_(std::move(send)), period_(1.0 / rate_hz) {
    thread_ = std::thread([this] {
      std::unique_lock lock(mu_);
      while (!stop_) {
        const double v = value_;
        lock.unlock();
        send_(v);
        lock.lock();
        cv_.wait_for(lock, std::chrono::duration<double>(period_), [this] { return stop_; });
      }
    });
  }
  ~Streamer() {
    {
      std::lock_guard lock(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  void set(double v) {
    {
      std::lock_guard lock(mu_);
      value_ = v;
    }
    send_(v);  // at once, from the caller's thread (the measured one)
  }

 private:
  std::function<void(double)> send_;
  double period_;
  std::mutex mu_;
  std::condition_variable cv_;
  double value_ = 0;
  bool stop_ = false;
  std::thread thread_;
};

void to_frame(benchmark::State& state, double rate_hz, station::InputSource source, bool leader_gripper = false) {
  const RobotModel model = thesis_5dof_model();
  station::StationOptions o;
  o.rate_hz = rate_hz;
  o.collision = false;
  auto st = std::make_unique<station::Station>(model, Calibration::thesis_default(model), station::make_backend("sim", {}), o);
  auto hand_owned = std::make_unique<HandDevice>();
  HandDevice* hand = hand_owned.get();
  if (source != station::InputSource::phone) st->add_input_device(source, std::move(hand_owned));
  st->start(5s);
  st->handle({{"type", "arm"}});
  if (source != station::InputSource::leader) st->handle({{"type", "mode"}, {"mode", "inverse"}});
  st->handle({{"type", "input_select"}, {"source", station::to_string(source)}});
  const station::StationSnapshot s0 = st->snapshot();
  input::JointSample js;
  js.count = s0.dof;
  for (int i = 0; i < s0.dof; ++i) js.q[static_cast<std::size_t>(i)] = s0.q_commanded_rad[static_cast<std::size_t>(i)];
  auto send = [&](double angle_rad) {
    if (source == station::InputSource::leader) {
      input::JointSample x = js;
      if (leader_gripper) {  // the jaw follows the leader's gripper at once (no joint ramp)
        x.has_gripper = true;
        x.gripper_open = angle_rad > 0 ? 1 : 0;
      } else {
        x.q[0] += angle_rad;
      }
      hand->sink_->joints(x);
    } else {
      // A turn about the tool's approach axis (the five-joint arm's wrist roll takes it whole).
      Eigen::Matrix3d R;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) R(r, c) = s0.T_base_tool_commanded.m[static_cast<std::size_t>(4 * r + c)];
      const Eigen::Quaterniond q(Eigen::AngleAxisd(angle_rad, R.col(2)));
      if (source == station::InputSource::imu) {
        input::OrientationSample x;
        x.q_ref_device = q;
        hand->sink_->orientation(x);
      } else {
        st->handle({{"type", "input_sample"}, {"source", "phone"}, {"orientation_wxyz", {q.w(), q.x(), q.y(), q.z()}}, {"deadman", true}});
      }
    }
  };
  const double device_hz = source == station::InputSource::leader ? 200 : source == station::InputSource::imu ? 50 : 60;
  Streamer stream(send, device_hz);
  std::this_thread::sleep_for(50ms);
  if (source != station::InputSource::phone) st->handle({{"type", "clutch"}, {"engaged", true}});
  std::vector<double> ms;
  std::mt19937 rng(1717);
  std::uniform_int_distribution<int> pause_us(0, static_cast<int>(1e6 / rate_hz));
  bool out = false;
  for (auto _ : state) {
    if (!settled(*st, 2s) || !st->snapshot().input_engaged) {
      state.SkipWithError(("the arm did not settle engaged: " + std::string(station::to_string(st->snapshot().state)) + ", " +
                           st->snapshot().input_reason.data()).c_str());
      break;
    }
    std::this_thread::sleep_for(std::chrono::microseconds(pause_us(rng)));
    const station::BackendStatus before = st->backend().status();
    out = !out;
    const auto t0 = Clock::now();
    stream.set(out ? 2 * kDeg : 0);
    for (;;) {
      const station::BackendStatus b = st->backend().status();
      if (b.acked_at > t0 && b.acked_us != before.acked_us) {
        const double s = std::chrono::duration<double>(b.acked_at - t0).count();
        state.SetIterationTime(s);
        ms.push_back(s * 1e3);
        break;
      }
      if (Clock::now() - t0 > 2s) {
        state.SkipWithError("no ACK of a changed pulse within 2 s");
        break;
      }
      std::this_thread::sleep_for(50us);
    }
  }
  st->stop();
  report(state, ms);
}

void BM_to_frame_leader_100(benchmark::State& s) { to_frame(s, 100, station::InputSource::leader); }
void BM_to_frame_leader_500(benchmark::State& s) { to_frame(s, 500, station::InputSource::leader); }
void BM_to_frame_leader_gripper_100(benchmark::State& s) { to_frame(s, 100, station::InputSource::leader, true); }
void BM_to_frame_leader_gripper_500(benchmark::State& s) { to_frame(s, 500, station::InputSource::leader, true); }
void BM_to_frame_imu_100(benchmark::State& s) { to_frame(s, 100, station::InputSource::imu); }
void BM_to_frame_imu_500(benchmark::State& s) { to_frame(s, 500, station::InputSource::imu); }
void BM_to_frame_phone_100(benchmark::State& s) { to_frame(s, 100, station::InputSource::phone); }
void BM_to_frame_phone_500(benchmark::State& s) { to_frame(s, 500, station::InputSource::phone); }

// Both arms in simavr: the leader's pots to the follower's emitted pulse.
void BM_leader_to_pulse_simavr(benchmark::State& state) {
  input::PotLeaderSimOptions lo;
  lo.avrsim_exe = TELEARM_AVRSIM_EXE;
  input::PotLeaderSim leader(input::default_pot_leader_calibration(), lo);
  ::setenv("TELEARM_FIRMWARE_ELF", TELEARM_FIRMWARE_ELF, 0);
  const RobotModel model = thesis_5dof_model();
  station::StationOptions o;
  o.collision = false;
  station::BackendOptions bo;
  bo.self_exe = TELEARM_AVRSIM_EXE;  // telearm-avrsim is found next to it
  auto st = std::make_unique<station::Station>(model, Calibration::thesis_default(model), station::make_backend("avrsim", bo), o);
  st->add_input_device(station::InputSource::leader, leader.make_device());
  st->start(20s);
  if (!st->wait_for([](const station::StationSnapshot& x) { return x.state == station::StationState::idle && x.measured_valid; }, 20s)) {
    state.SkipWithError("the follower in simavr did not come up");
    return;
  }
  st->handle({{"type", "arm"}});
  const station::StationSnapshot s0 = st->snapshot();
  std::array<double, 5> q{};
  for (std::size_t i = 0; i < 5; ++i) q[i] = s0.q_commanded_rad[i];
  leader.set_angles(q);
  std::this_thread::sleep_for(100ms);
  st->handle({{"type", "input_select"}, {"source", "leader"}});
  const json r = st->handle({{"type", "clutch"}, {"engaged", true}});
  if (!r.value("ok", false)) {
    state.SkipWithError(("clutch refused: " + r.dump()).c_str());
    return;
  }
  const int ch = st->calibration().joints[0].servo_channel;
  std::vector<double> ms;
  std::mt19937 rng(1818);
  std::uniform_int_distribution<int> pause_us(0, 10000);
  bool out = false;
  for (auto _ : state) {
    if (!settled(*st, 5s)) {
      state.SkipWithError("the follower did not settle");
      break;
    }
    std::this_thread::sleep_for(std::chrono::microseconds(pause_us(rng)));
    const double before = st->backend().status().current_us[static_cast<std::size_t>(ch)];
    out = !out;
    std::array<double, 5> target = q;
    target[0] += out ? 3 * kDeg : 0;
    const auto t0 = Clock::now();
    leader.set_angles(target);  // returns when the simulator has set the pins
    for (;;) {
      if (std::abs(st->backend().status().current_us[static_cast<std::size_t>(ch)] - before) >= 0.5) {
        const double s = std::chrono::duration<double>(Clock::now() - t0).count();
        state.SetIterationTime(s);
        ms.push_back(s * 1e3);
        break;
      }
      if (Clock::now() - t0 > 3s) {
        const station::StationSnapshot x = st->snapshot();
        state.SkipWithError(fmt::format("the follower's pulse did not change within 3 s: {}, engaged {}, {}, telemetry age {:.3f} s", station::to_string(x.state),
                                        x.input_engaged, x.input_reason.data(), x.backend.telemetry_age_s).c_str());
        break;
      }
      std::this_thread::sleep_for(100us);
    }
  }
  st->stop();
  report(state, ms);
}

}  // namespace

BENCHMARK(BM_to_frame_leader_100)->Name("input/to_frame_leader_100hz")->Iterations(200)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_to_frame_leader_500)->Name("input/to_frame_leader_500hz")->Iterations(200)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_to_frame_leader_gripper_100)->Name("input/to_frame_leader_gripper_100hz")->Iterations(200)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_to_frame_leader_gripper_500)->Name("input/to_frame_leader_gripper_500hz")->Iterations(200)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_to_frame_imu_100)->Name("input/to_frame_imu_100hz")->Iterations(200)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_to_frame_imu_500)->Name("input/to_frame_imu_500hz")->Iterations(200)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_to_frame_phone_100)->Name("input/to_frame_phone_100hz")->Iterations(200)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_to_frame_phone_500)->Name("input/to_frame_phone_500hz")->Iterations(200)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_leader_to_pulse_simavr)->Name("input/leader_to_pulse_simavr")->Iterations(60)->UseManualTime()->Unit(benchmark::kMillisecond);
