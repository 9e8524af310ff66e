// One teleoperation control step (input -> fixtures -> IK -> limits -> calibration -> encoded
// frame), the hot path of the station's control thread.
//   teleop/control_step       mean time per step (Google Benchmark's own timing)
//   teleop/control_step_p99   the same steps timed one by one (steady_clock around each, ~20-40 ns
//                             of it clock overhead): counters p50_us, p99_us, max_us over 100k steps
#include "telearm/link/protocol/protocol.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/motion/teleop_servo.hpp"
#include "telearm/station/calibration.hpp"

#include <benchmark/benchmark.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <vector>
#include <cmath>
#include <cstdint>

namespace {

using namespace telearm;
using namespace telearm::motion;

// The measured scene: a tool-twist circle in a plane fixture beside a keep-out sphere, with the
// thesis calibration and one encoded SET_TARGETS frame per step.
struct StepRig {
  const RobotModel& model;
  Calibration cal;
  TeleopServo servo;
  OperatorInput in;
  std::array<double, 6> pulses{1500, 1500, 1500, 1500, 1500, 1500};
  std::uint8_t frame[protocol::kMaxFrameSize];
  std::uint8_t seq = 0;
  double t = 0;
  std::size_t bytes = 0;

  static Eigen::VectorXd start_q() {
    Eigen::VectorXd q0(5);
    q0 << 0, 60 * M_PI / 180, -90 * M_PI / 180, -60 * M_PI / 180, 0;
    return q0;
  }
  explicit StepRig(const RobotModel& m) : model(m), cal(Calibration::thesis_default(m)), servo(m, ServoLimits{}, start_q()) {
    const Eigen::Vector3d start = servo.T_base_tool_commanded().translation();
    servo.set_fixtures({PlaneFixture{start, Eigen::Vector3d::UnitZ()}, KeepOutSphere{start + Eigen::Vector3d(0, 120, 0), 25}});
    in.kind = InputKind::tool_twist;
  }
  void step() {
    const double dt = 0.01;
    in.t_s = t;
    // A slow circle in the plane: every step moves, so IK and fixtures always run.
    in.linear_mm_s = Eigen::Vector3d(30 * std::cos(t), 30 * std::sin(t), 5);
    servo.step(in, dt, t);
    cal.pulses_from_joints(servo.q_commanded(), pulses, 1500);
    protocol::SetTargets st;
    st.count = 6;
    for (int i = 0; i < 6; ++i) st.target_us[i] = static_cast<std::uint16_t>(std::lround(pulses[static_cast<size_t>(i)]));
    bytes = protocol::encode(st, seq++, frame, sizeof frame);
    benchmark::DoNotOptimize(frame);
    t += dt;
  }
};

void BM_teleop_step(benchmark::State& state) {
  static const RobotModel model = thesis_5dof_model();
  StepRig rig(model);
  for (auto _ : state) rig.step();
  state.counters["frame_bytes"] = static_cast<double>(rig.bytes);
}

void BM_teleop_step_p99(benchmark::State& state) {
  static const RobotModel model = thesis_5dof_model();
  constexpr std::size_t kSteps = 100000;
  std::vector<double> us(kSteps);
  for (auto _ : state) {
    StepRig rig(model);
    for (std::size_t i = 0; i < kSteps; ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      rig.step();
      us[i] = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
    }
  }
  std::sort(us.begin(), us.end());
  state.counters["p50_us"] = us[kSteps / 2];
  state.counters["p99_us"] = us[kSteps * 99 / 100];
  state.counters["max_us"] = us.back();
}
BENCHMARK(BM_teleop_step)->Name("teleop/control_step");
BENCHMARK(BM_teleop_step_p99)->Name("teleop/control_step_p99")->Iterations(1)->Unit(benchmark::kMillisecond);

}  // namespace
