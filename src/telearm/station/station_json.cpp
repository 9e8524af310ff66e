// station_json.cpp — what the Station says: the state document (docs/api.md "state"), its
// health counters, the welcome (model, joints, visuals) and the scene with the carried object.
#include "telearm/station/station.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/jacobian.hpp"
#include "telearm/model/mesh_reference.hpp"
#include "telearm/planning/collision_model.hpp"
#include "telearm/planning/planner.hpp"
#include "telearm/station/recorder.hpp"
#include "telearm/station/station_internal.hpp"

#include <Eigen/SVD>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace telearm::station {

using nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace detail;

namespace {

// The URL a mesh file is served at (`telearm run` serves the URDF's directory under /meshes/):
// package://NAME/rest -> /meshes/rest (the URDF's directory stands in for every package root),
// a relative path -> /meshes/path; absolute paths, file:// and other schemes, and paths with
// ".." have no URL (null): they are outside what is served.
json mesh_url(const std::string& path) {
  const std::optional<std::string> rel = mesh_path_in_urdf_dir(path);
  if (!rel || rel->find("..") != std::string::npos) return nullptr;
  return "/meshes/" + *rel;
}

const char* shape_kind_name(ShapeKind k) {
  switch (k) {
    case ShapeKind::box: return "box";
    case ShapeKind::cylinder: return "cylinder";
    case ShapeKind::sphere: return "sphere";
    case ShapeKind::mesh: return "mesh";
  }
  return "?";
}

json row_major_3x4(const Eigen::Isometry3d& T) {
  json m = json::array();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m.push_back(T.linear()(r, c));
    m.push_back(T.translation()[r]);
  }
  return m;
}

// The model's visual shapes for the UI, each on a state frame (frames_commanded index: frame f
// is T_base_link[f], which is where LinkGeometry::frame points; shapes on frames the state
// does not carry are left out).
// Shapes on the gripper's jaw ("jaw": true) are placed in the state's gripper_joint frames
// instead; their "frame" is the one the jaw hangs off.
json visuals_json(const RobotModel& model, int state_frames) {
  json out = json::array();
  for (const LinkGeometry& g : model.link_geometry()) {
    if (g.frame < 0 || g.frame + 1 >= state_frames) continue;  // the last state frame is the tool
    for (const Shape& sh : g.visuals) {
      json v = {{"frame", g.frame}, {"link", g.link_name}, {"T_frame_shape", row_major_3x4(g.T_frame_link * sh.T_link_shape)},
                {"kind", shape_kind_name(sh.kind)}, {"material", sh.material}};
      if (g.on_jaw) v["jaw"] = true;
      switch (sh.kind) {
        case ShapeKind::box: v["size_mm"] = vec3(sh.box_size_mm); break;
        case ShapeKind::cylinder:
          v["radius_mm"] = sh.radius_mm;
          v["length_mm"] = sh.length_mm;
          break;
        case ShapeKind::sphere: v["radius_mm"] = sh.radius_mm; break;
        case ShapeKind::mesh:
          v["mesh_url"] = mesh_url(sh.mesh_path);
          v["mesh_path"] = sh.mesh_path;
          v["scale"] = vec3(sh.mesh_scale);
          break;
      }
      out.push_back(std::move(v));
    }
  }
  return out;
}

}  // namespace

// The device, link and control counters of a snapshot: part of every state, and what the
// recorder keeps once a second as link statistics.
json detail::health_json(const StationSnapshot& s) {
  const BackendStatus& b = s.backend;
  json pulses = json::array(), commanded = json::array();
  for (size_t c = 0; c < b.current_us.size(); ++c) {
    pulses.push_back(b.current_us[c]);
    commanded.push_back(b.commanded_us[c]);
  }
  const double age = std::isfinite(b.telemetry_age_s) ? b.telemetry_age_s : -1;
  // Bus servos, by channel (only channels with a servo; empty for the other backends): which
  // one is silent or reports a fault, by name.
  json servos = json::array();
  for (size_t c = 0; c < b.servos.size(); ++c) {
    const ServoHealth& h = b.servos[c];
    if (h.id == 0) continue;
    json faults = json::array();
    for (int bit = 0; bit < 8; ++bit)
      if (h.fault_bits & (1u << bit)) faults.push_back(servo_fault_name(bit));
    servos.push_back({{"channel", c}, {"id", h.id}, {"faults", faults}, {"stale", h.stale},
                      {"silent_s", std::isfinite(h.silent_s) ? h.silent_s : -1}, {"replies", h.replies_ok},
                      {"missed", h.missed}, {"load_percent", h.load_percent}, {"voltage_v", h.voltage_v},
                      {"temperature_c", h.temperature_c}});
  }
  return {
      {"device",
       {{"status", to_string(b.device)},
        {"pulses_us", pulses},
        {"commanded_us", commanded},
        {"outputs_on", b.outputs_on},
        {"telemetry_age_s", age},
        {"clamp_mask", b.last_clamp_mask},
        {"targets_sent", b.targets_sent},
        {"targets_skipped", b.targets_skipped},
        {"targets_refused", b.targets_refused},
        {"servos", servos}}},
      {"link",
       {{"rtt_p50_ms", b.link.rtt.p50_ms},
        {"rtt_p99_ms", b.link.rtt.p99_ms},
        {"frames_sent", b.link.frames_sent},
        {"frames_received", b.link.frames_received},
        {"retransmits", b.link.retransmits},
        {"crc_errors", b.link.host_crc_errors},
        {"timeouts", b.link.timeouts},
        {"link_losses", b.link.link_losses},
        {"device_crc_errors", b.link.device_crc_errors}}},
      {"control",
       {{"rate_hz", s.rate_hz},
        {"overruns", s.overruns},
        {"ticks", s.ticks},
        {"cycle_p99_us", s.cycle_p99_us},
        {"cycle_max_us", s.cycle_max_us},
        {"jitter_p99_us", s.jitter_p99_us},
        {"pulses_refused", s.pulses_refused},
        {"clearance_us", s.clearance_cycle_us}}}
  };
}

namespace {
// The commanded arm's closest pair, or null when nothing is there to measure.
json clearance_json(const StationSnapshot& s) {
  if (!std::isfinite(s.clearance_mm)) return nullptr;
  const auto v = [](const std::array<double, 3>& p) { return json::array({p[0], p[1], p[2]}); };
  return {{"distance_mm", s.clearance_mm},
          {"contact", s.clearance_contact},
          {"between", std::string(s.clearance_between.data())},
          {"point_a_mm", v(s.clearance_a_mm)},
          {"point_b_mm", v(s.clearance_b_mm)}};
}

// The tool point's velocity-manipulability ellipsoid for unit joint speed: { v = J_v qd : |qd| <= 1 },
// J_v the position rows of the geometric Jacobian (mm/s per rad/s). Its semi-axes are J_v's left
// singular vectors scaled by the singular values; one shrinks to 0 at a singularity.
json ellipsoid_json(const StationSnapshot& s, const RobotModel& model) {
  FkWorkspace fk(model);
  forward_kinematics(model, std::span<const double>(s.q_commanded_rad.data(), static_cast<size_t>(s.dof)), fk);
  Jacobian J(6, model.dof());
  geometric_jacobian(model, fk, J);
  const Eigen::MatrixXd Jv = J.topRows(3);
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(Jv, Eigen::ComputeFullU);
  json radii = json::array(), axes = json::array();
  const Eigen::VectorXd sv = svd.singularValues();
  for (int k = 0; k < 3; ++k) {
    radii.push_back(k < sv.size() ? sv[k] : 0.0);
    axes.push_back(vec3(svd.matrixU().col(k)));
  }
  return {{"radii_mm_s", radii}, {"axes", axes}};
}
}  // namespace

json Station::state() {
  json j = state_to_json(snapshot(), model_);
  std::lock_guard lock(scene_mu_);
  j["grasped"] = grasped_id_.empty() ? json(nullptr) : json(grasped_id_);
  return j;
}

namespace {
// The input sources as the state carries them (docs/input.md).
json input_json(const StationSnapshot& s) {
  json sources = json::array();
  for (int i = 0; i < kInputSources; ++i) {
    const std::size_t u = static_cast<std::size_t>(i);
    json e = {{"name", to_string(static_cast<InputSource>(i))}, {"available", s.input_available[u]}};
    if (s.input_age_s[u] >= 0) {
      e["age_ms"] = s.input_age_s[u] * 1000;
      e["samples"] = s.input_samples[u];
    }
    if (s.input_errors[u] > 0) {  // a device's own errors and the samples the hub refused
      e["errors"] = s.input_errors[u];
      e["last_error"] = std::string(s.input_last_error[u].data());
    }
    sources.push_back(std::move(e));
  }
  json j = {{"source", to_string(s.input_source)},
            {"engaged", s.input_engaged},
            {"status", s.input_engaged ? input::to_string(s.input_status) : (s.input_stale && s.input_source != InputSource::browser ? "stale" : "disengaged")},
            {"scale", s.input_scale},
            {"reason", std::string(s.input_reason.data())},
            {"sources", std::move(sources)}};
  if (s.input_source == InputSource::leader) {
    j["mapping"] = s.input_mapping == input::JointFollower::Mapping::absolute ? "absolute" : "relative";
    j["error_deg"] = s.input_error_rad / kDeg;
    j["error_joint"] = s.input_error_joint;
  } else if (s.input_source == InputSource::imu || s.input_source == InputSource::phone) {
    j["mapping"] = input::to_string(s.input_device_mapping);
  }
  return j;
}
}  // namespace

json Station::state_to_json(const StationSnapshot& s, const RobotModel& model) {
  const size_t n = static_cast<size_t>(s.dof);
  json qc = json::array(), qm = json::array();
  for (size_t i = 0; i < n; ++i) {
    qc.push_back(s.q_commanded_rad[i] / kDeg);
    qm.push_back(s.q_measured_rad[i] / kDeg);
  }
  json fc = json::array(), fm = json::array();
  for (int f = 0; f < s.frame_count; ++f) {
    fc.push_back(s.frames_commanded[static_cast<size_t>(f)].m);
    fm.push_back(s.frames_measured[static_cast<size_t>(f)].m);
  }
  const Eigen::Isometry3d T = iso(s.T_base_tool_commanded);
  json tool = pose_json(T);
  const ZyxAngles ap = approach_angles_from_rotation(T.linear());
  tool["approach_deg"] = json::array({ap.yaw_rad / kDeg, ap.pitch_rad / kDeg});
  // Frame 3 (the elbow frame, thesis Fig. 4.4e): the tool seen from it.
  if (s.frame_count > 4) tool["frame3"] = pose_json(iso(s.frames_commanded[3]).inverse() * T);
  tool["n"] = vec3(T.linear().col(0));
  tool["s"] = vec3(T.linear().col(1));
  tool["a"] = vec3(T.linear().col(2));
  const NodeLines nl = node_lines(T.linear());
  tool["node_N"] = vec3(nl.N);
  tool["node_L"] = vec3(nl.L);
  json j = {
      {"type", "state"},
      {"seq", s.seq},
      {"t_s", s.t_s},
      {"state", to_string(s.state)},
      {"mode", to_string(s.mode)},
      {"step", motion::to_string(s.step)},
      {"q_commanded_deg", qc},
      {"q_measured_deg", qm},
      {"measured_valid", s.measured_valid},
      {"gripper_open", s.gripper_open},
      {"tool", tool},
      {"tool_measured", pose_json(iso(s.T_base_tool_measured))},
      {"frames_commanded", fc},
      {"frames_measured", fm},
      {"reachability", telearm::to_string(s.reachability)},
      {"residual_mm", s.residual_mm},
      {"residual_deg", s.residual_rad / kDeg},
      {"speed_scale", s.speed_scale},
      {"manipulability", s.manipulability},
      {"recording", {{"active", s.recording}, {"session", s.recording ? json(s.recording_session) : json(nullptr)}}},
      {"trajectory",
       {{"state", to_string(s.playback)},
        {"index", s.playback_index},
        {"count", s.playback_count},
        {"speed", s.playback_speed},
        {"t_s", s.playback_t_s},
        {"duration_s", s.playback_duration_s},
        {"reason", std::string(s.playback_reason.data())}}},
  };
  // The jaw joint's value and the jaw link's frame (the page draws the jaw's shapes there).
  if (const std::optional<GripperJoint>& jaw = model.gripper(); jaw && s.has_jaw) {
    const bool prismatic = jaw->type == JointType::prismatic;
    const char* unit = prismatic ? "_mm" : "_deg";
    const double scale = prismatic ? 1.0 : 1.0 / kDeg;
    j["gripper_joint"] = {{"name", jaw->name},
                          {std::string("commanded") + unit, s.jaw_commanded * scale},
                          {std::string("measured") + unit, s.jaw_measured * scale},
                          {"frame_commanded", s.T_base_jaw_commanded.m},
                          {"frame_measured", s.T_base_jaw_measured.m}};
  }
  j["clearance"] = clearance_json(s);
  j["ellipsoid"] = ellipsoid_json(s, model);
  j["input"] = input_json(s);
  j.update(health_json(s));
  return j;
}

json Station::welcome() {
  json joints = json::array();
  const Eigen::VectorXd home = model_.home();
  for (int i = 0; i < dof_; ++i)
    joints.push_back({{"name", model_.actuated_joint(i).name},
                      {"min_deg", servo_->lower(i) / kDeg},
                      {"max_deg", servo_->upper(i) / kDeg},
                      {"max_velocity_deg_s", servo_->max_velocity(i) / kDeg},  // the servo's speed limit, scaled as min/max
                      {"home_deg", home[i] / kDeg},
                      {"frame", model_.joint_index(i)},
                      // The servo channel that drives it (-1: virtual), so the page can put a
                      // bus servo's faults (state device.servos[].channel) on the joint's row.
                      {"servo_channel", calibration_.joints[static_cast<size_t>(i)].servo_channel},
                      // Where the joint turns: about z of frames[frame] * T_frame_axis (the
                      // page's ghosts put the arm at joint values the state never carried).
                      {"T_frame_axis", Pose3x4::from(model_.actuated_joint(i).T_before).m}});
  const int frames = snapshot().frame_count;
  json links = json::array();
  for (int f = 0; f + 1 < frames; ++f) links.push_back({{"from", f}, {"to", f + 1}, {"radius_mm", options_.limits.link_radius_mm}});
  // The model's jaw joint, when it has one: what the `gripper` command (0 closed .. 1 open) drives.
  json gripper_joint = nullptr;
  if (const std::optional<GripperJoint>& jaw = model_.gripper()) {
    const bool prismatic = jaw->type == JointType::prismatic;
    const double scale = prismatic ? 1.0 : 1.0 / kDeg;
    gripper_joint = {{"name", jaw->name}, {"link", jaw->link_name}, {"type", prismatic ? "prismatic" : "revolute"}, {"frame", jaw->frame}};
    gripper_joint[prismatic ? "closed_mm" : "closed_deg"] = jaw->min * scale;
    gripper_joint[prismatic ? "open_mm" : "open_deg"] = jaw->max * scale;
  }
  api::Welcome w;
  w.model = {{"name", model_.name()}, {"dof", dof_}, {"joints", joints},
             {"gripper", calibration_.gripper_channel >= 0 || model_.gripper().has_value()}, {"gripper_joint", gripper_joint},
             {"gripper_channel", calibration_.gripper_channel},
             {"links", links}, {"visuals", visuals_json(model_, frames)}};
  w.scene = scene();
  w.robot = options_.robot.empty() ? backend_->describe() : options_.robot;
  w.backend = backend_->describe();
  w.firmware = backend_->firmware();
  w.telemetry_hz = options_.telemetry_hz;
  w.rate_hz = options_.rate_hz;
  w.modes = mode_names();
  w.recording_available = recorder_ != nullptr;
  if (collision_model_)
    w.planning = {{"algorithms", planning::planner_names()},
                  {"slow_within_mm", options_.limits.clearance_slow_mm},
                  {"stop_at_mm", options_.limits.clearance_stop_mm},
                  {"collision_geometry", collision_model_->capsules() ? "capsules" : "urdf"}};
  {
    std::lock_guard lock(scene_mu_);
    if (!grasped_id_.empty()) w.grasped = grasped_id_;
  }
  json sources = json::array(), devices = json::object();
  for (int i = 0; i < kInputSources; ++i) {
    const InputSource src = static_cast<InputSource>(i);
    if (!inputs_.available(src)) continue;
    sources.push_back(to_string(src));
    if (const std::string d = inputs_.info(src).describe; !d.empty()) devices[to_string(src)] = d;
  }
  w.input = {{"sources", sources}, {"devices", devices}, {"scale_min", api::kInputScaleMin}, {"scale_max", api::kInputScaleMax},
             {"engage_threshold_deg", input::JointFollower::Options{}.engage_threshold_rad / kDeg}};
  return api::encode(w);
}

json Station::scene() {
  std::lock_guard lock(scene_mu_);
  json doc = scene_.to_json();
  if (!grasped_id_.empty()) {  // the carried object where the tool has it now
    const Eigen::Isometry3d T = iso(snapshot().T_base_tool_commanded) * T_tool_grasped_;
    for (json& item : doc["items"])
      if (item["id"] == grasped_id_) {
        item["position_mm"] = vec3(T.translation());
        item["zyx_deg"] = zyx_deg(T.linear());
      }
  }
  return doc;
}

std::uint64_t Station::scene_version() { return scene_version_.load(); }

}  // namespace telearm::station
