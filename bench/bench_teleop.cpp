// One teleoperation control step (input -> fixtures -> IK -> limits -> calibration -> encoded
// frame), the hot path of the station's control thread.
#include "telearm/link/protocol/protocol.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/motion/teleop_servo.hpp"
#include "telearm/station/calibration.hpp"

#include <benchmark/benchmark.h>

#include <array>
#include <cmath>
#include <cstdint>

namespace {

using namespace telearm;
using namespace telearm::motion;

void BM_teleop_step(benchmark::State& state) {
  static const RobotModel model = thesis_5dof_model();
  const Calibration cal = Calibration::thesis_default(model);
  Eigen::VectorXd q0(5);
  q0 << 0, 60 * M_PI / 180, -90 * M_PI / 180, -60 * M_PI / 180, 0;
  TeleopServo servo(model, ServoLimits{}, q0);
  const Eigen::Vector3d start = servo.T_base_tool_commanded().translation();
  servo.set_fixtures({PlaneFixture{start, Eigen::Vector3d::UnitZ()},
                      KeepOutSphere{start + Eigen::Vector3d(0, 120, 0), 25}});
  OperatorInput in;
  in.kind = InputKind::tool_twist;
  std::array<double, 6> pulses{1500, 1500, 1500, 1500, 1500, 1500};
  std::uint8_t frame[protocol::kMaxFrameSize];
  std::uint8_t seq = 0;
  double t = 0;
  const double dt = 0.01;
  std::size_t bytes = 0;
  for (auto _ : state) {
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
  state.counters["frame_bytes"] = static_cast<double>(bytes);
}
BENCHMARK(BM_teleop_step)->Name("teleop/control_step");

}  // namespace
