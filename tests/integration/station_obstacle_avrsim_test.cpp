// The thesis's obstacle experiment (docs/thesis.md §5, experiment 4.2) on the real firmware in simavr,
// driven the way an automation would: `telearm script --robot avrsim --scene FILE`. The operator
// drags the tool along an arc straight through a keep-out sphere; the check is independent of
// the station's own state: the pulse widths simavr measured on the firmware's servo pins are
// mapped back through the calibration and FK, and that tool point must never be inside the
// sphere, while the tool still travels along the drag up to the sphere.
#include "run_command.hpp"
#include "thesis_obstacle_case.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/station/calibration.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <fmt/format.h>

#include <fstream>
#include <sstream>

using nlohmann::json;
using telearm::testing::run_command;

namespace {
constexpr double kDeg = M_PI / 180;

using ThesisArm = telearm::testing::ThesisObstacleCase;

std::string pose_line(const Eigen::Isometry3d& T) { return "{\"type\":\"tool_pose\"," + ThesisArm::pose_fields(T) + "}\n"; }

}  // namespace

TEST(StationObstacleAvrsim, DraggedToolNeverEntersTheSphereOnTheRealFirmware) {
  const ThesisArm s;
  const auto dir = std::filesystem::temp_directory_path() / ("telearm_obstacle_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const Eigen::Vector3d centre = s.pose(0).translation();
  const double radius = 25;
  std::ofstream(dir / "scene.json") << json{{"version", 1},
                                            {"items", {{{"id", "obstacle"}, {"kind", "keep_out_sphere"}, {"center_mm", {centre.x(), centre.y(), centre.z()}}, {"radius_mm", radius}}}}}
                                           .dump();
  // Reach the start outside the sphere, then drag across it in 100 steps over 3 s.
  std::string script = "{\"type\":\"arm\"}\n{\"type\":\"mode\",\"mode\":\"restricted\"}\n" + pose_line(s.pose(-30)) +
                       "{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":10}\n";
  for (int k = 0; k <= 100; ++k) script += pose_line(s.pose(-30 + 0.6 * k)) + "{\"type\":\"wait\",\"s\":0.03}\n";
  script += "{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":10}\n{\"type\":\"disarm\"}\n";

  const std::string log = (dir / "avrsim.jsonl").string();
  const auto r = run_command(fmt::format("script --robot avrsim --scene {} --avrsim-log {} --avrsim-report-hz 100 --state-hz 0 --db {}",
                                         (dir / "scene.json").string(), log, (dir / "rec.sqlite").string()),
                             script);
  std::string refused;
  {
    std::istringstream out(r.out);
    for (std::string l; std::getline(out, l);)
      if (l.find("\"ok\":false") != std::string::npos) refused += l + "\n";
  }
  ASSERT_EQ(r.exit_code, 0) << r.err << "\n" << refused;

  // The simulator's measurements: tool point from the measured pulses of channels 0..4.
  std::ifstream in(log);
  std::string line;
  int samples = 0;
  double closest = INFINITY, max_y = -INFINITY;
  while (std::getline(in, line)) {
    const std::optional<std::array<double, 5>> q = s.measured_q(json::parse(line, nullptr, false));
    if (!q) continue;  // not a pulse line, or outputs off (before arming)
    const Eigen::Vector3d p = telearm::tool_pose(s.model, std::span<const double>(q->data(), q->size())).translation();
    closest = std::min(closest, (p - centre).norm());
    max_y = std::max(max_y, p.y());
    ++samples;
  }
  ASSERT_GT(samples, 100) << "too few pulse measurements in " << log;
  // 1 µs of pulse is 0.1 deg of servo; 2 mm covers the measurement at the arm's reach.
  EXPECT_GE(closest, radius - 2.0) << "the measured tool entered the keep-out sphere";
  EXPECT_GT(max_y, s.pose(-30).translation().y() + 30) << "the tool did not follow the drag toward the sphere";
  EXPECT_LT(closest, radius + 30) << "the tool stopped short of the sphere";
  std::printf("obstacle experiment: %d pulse samples, closest measured tool approach %.1f mm (sphere radius %.0f mm)\n", samples, closest, radius);
  std::filesystem::remove_all(dir);
}
