// Internal to the Station's own files (station.cpp: lifecycle and the control loop;
// station_commands.cpp: every message; station_json.cpp: what the station says — state, welcome,
// scene): the shared helpers and the prepared-trajectory type. Not part of any API.
#pragma once

#include "telearm/api/commands.hpp"
#include "telearm/api/replies.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/station/station.hpp"
#include "telearm/units.hpp"

#include <fmt/format.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace telearm::station {
namespace detail {

using nlohmann::json;

// A refused command: `code` is the API's error code (docs/api.md).
struct CommandError : std::runtime_error {
  CommandError(api::ErrorCode c, const std::string& what) : std::runtime_error(what), code(c) {}
  api::ErrorCode code;
};

// Jobs waiting for the device or storage thread before new ones are refused as busy.
constexpr std::size_t kMaxQueuedJobs = 32;

[[noreturn]] inline void voided(std::string_view type) {
  throw CommandError(api::ErrorCode::voided, fmt::format("{}: voided by an e-stop that arrived after it (nothing was done)", type));
}

// Runs `f` (it returns the reply's own fields) and turns its outcome into the reply (never
// throws for bad input): CommandError carries its code, std::out_of_range is not_found (an
// unknown id), any other exception bad_message.
template <class F>
json reply_from(const json& id, F&& f) {
  try {
    return api::encode(api::Reply::success(id, f()));
  } catch (const CommandError& e) {
    return api::encode(api::Reply::failure(id, e.code, e.what()));
  } catch (const std::out_of_range& e) {
    return api::encode(api::Reply::failure(id, api::ErrorCode::not_found, e.what()));
  } catch (const std::exception& e) {
    return api::encode(api::Reply::failure(id, api::ErrorCode::bad_message, e.what()));
  }
}

inline Mode mode_from(api::ModeName m) {
  switch (m) {
    case api::ModeName::direct: return Mode::direct;
    case api::ModeName::inverse: return Mode::inverse;
    case api::ModeName::restricted: return Mode::restricted;
    case api::ModeName::constrained: return Mode::constrained;
    case api::ModeName::trajectory: return Mode::trajectory;
    case api::ModeName::planned: return Mode::planned;
  }
  return Mode::direct;
}
inline api::ModeName api_mode(Mode m) {
  switch (m) {
    case Mode::direct: return api::ModeName::direct;
    case Mode::inverse: return api::ModeName::inverse;
    case Mode::restricted: return api::ModeName::restricted;
    case Mode::constrained: return api::ModeName::constrained;
    case Mode::trajectory: return api::ModeName::trajectory;
    case Mode::planned: return api::ModeName::planned;
  }
  return api::ModeName::direct;
}
/// The modes' names, in the registry's order (the welcome lists them).
inline std::vector<std::string> mode_names() {
  std::vector<std::string> out;
  for (api::ModeName m : {api::ModeName::direct, api::ModeName::inverse, api::ModeName::restricted, api::ModeName::constrained, api::ModeName::trajectory,
                         api::ModeName::planned})
    out.emplace_back(api::to_string(m));
  return out;
}

/// The joint speed and acceleration limits trajectories are timed with: 80 % of the servo's
/// (ServoLimits; 0 entries: the model's max_velocity, else 1 rad/s, and 4 rad/s^2), so the servo
/// following them always keeps up.
inline void playback_limits(const RobotModel& model, const motion::ServoLimits& limits, Eigen::VectorXd& vmax, Eigen::VectorXd& amax) {
  const int dof = model.dof();
  vmax.resize(dof);
  amax.resize(dof);
  for (int i = 0; i < dof; ++i) {
    const std::size_t u = static_cast<std::size_t>(i);
    const double v = limits.max_velocity_rad_s[u], a = limits.max_acceleration_rad_s2[u];
    vmax[i] = 0.8 * (v > 0 ? v : (model.actuated_joint(i).max_velocity > 0 ? model.actuated_joint(i).max_velocity : 1.0));
    amax[i] = 0.8 * (a > 0 ? a : 4.0);
  }
}

inline json vec3(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }

inline Eigen::Isometry3d iso(const Pose3x4& p) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T.linear()(r, c) = p.m[static_cast<size_t>(4 * r + c)];
    T.translation()[r] = p.m[static_cast<size_t>(4 * r + 3)];
  }
  return T;
}

inline json zyx_deg(const Eigen::Matrix3d& R) {
  const ZyxAngles a = zyx_from_rotation(R);
  return json::array({a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg});
}

inline json pose_json(const Eigen::Isometry3d& T) { return {{"position_mm", vec3(T.translation())}, {"zyx_deg", zyx_deg(T.linear())}}; }

// The device, link and control counters of a snapshot: part of every state, and what the
// recorder keeps once a second as link statistics (station_json.cpp).
json health_json(const StationSnapshot& s);

}  // namespace detail

// A prepared trajectory: joint-space segments, task-space lines, or a recorded session's samples.
struct Station::Plan {
  enum class Kind { joint, task, recorded } kind = Kind::joint;
  std::vector<motion::JointMove> joint_moves;
  std::vector<motion::TaskLine> task_lines;
  std::optional<motion::SquadPath> orientation;  // task: SQUAD through every waypoint's orientation
  std::vector<double> start_s;  // per segment
  std::vector<double> sample_t;                     // recorded
  std::vector<std::array<double, kMaxDof>> sample_q;  // recorded
  double duration_s = 0;
  int count = 0;  // waypoints or samples
  // A planned path (`execute`, the planned mode): checked against the scene, so it is followed
  // at its own timing (the clearance guard still stops it, but does not slow it).
  bool checked = false;
  std::uint64_t planned_id = 0;
};

}  // namespace telearm::station
