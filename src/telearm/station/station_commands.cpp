// station_commands.cpp — every message the Station handles (docs/api.md), as typed commands
// (src/telearm/api/commands.hpp, decoded and checked by the registry before they come here): the
// e-stop path, the epoch that voids what came before an e-stop, the device and storage threads'
// commands, motion, scene, trajectories, recording, calibration. Station::Commands has one
// overload per command: a message the registry gains without a handler does not compile.
#include "telearm/station/station.hpp"

#include "telearm/api/commands.hpp"
#include "telearm/station/json_fields.hpp"
#include "telearm/station/recorder.hpp"
#include "telearm/station/station_internal.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <future>
#include <stdexcept>

namespace telearm::station {

using nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace detail;

namespace {
Eigen::Vector3d eig(const api::Vec3& v) { return {v.x, v.y, v.z}; }
Eigen::Matrix3d rotation_deg(const api::Vec3& zyx_deg) { return rotation_from_zyx({zyx_deg.x * kDeg, zyx_deg.y * kDeg, zyx_deg.z * kDeg}); }
}  // namespace

json Station::handle(const json& message) {
  api::Message m;
  try {
    m = api::decode(message, dof_);
  } catch (const api::DecodeError& e) {
    return api::encode(api::Reply::failure(e.id(), api::ErrorCode::bad_message, e.what()));
  }
  return handle(m);
}

json Station::handle(const api::Message& m) {
  std::promise<json> reply;
  std::future<json> f = reply.get_future();
  handle_async(m, estop_epoch_.load(), [&reply](json r) { reply.set_value(std::move(r)); });
  return f.get();  // every path calls done exactly once (JobThread answers cancelled jobs too)
}

void Station::handle_async(const api::Message& m, std::uint64_t epoch, std::function<void(json)> done) {
  const api::MessageSpec& spec = *m.spec;
  const json& id = m.id;
  if (spec.runs == api::Runs::script)
    return done(api::encode(api::Reply::failure(id, api::ErrorCode::bad_message, fmt::format("{}: only `telearm script` knows this message", spec.type))));

  // The e-stop is accepted whatever else the message holds (extra fields, any id): refusing it
  // over a detail would leave the arm moving. Its reply comes when the device has answered.
  if (m.is<api::Estop>()) {
    auto shared_done = std::make_shared<std::function<void(json)>>(std::move(done));
    estop_now([id, shared_done](bool ok, const std::string& why) {
      api::Reply r = ok ? api::Reply::success(id) : api::Reply::failure(id, api::ErrorCode::device, why);
      r.fields["latched"] = true;
      (*shared_done)(api::encode(r));
    });
    return;
  }
  if (epoch != estop_epoch_.load() && !spec.read_only) return done(reply_from(id, [&]() -> json { voided(spec.type); }));

  // What the operator did, while recording (motion inputs are in the samples already).
  if (api::is_operator_event(m.command)) {
    std::lock_guard lock(recorder_mu_);
    if (recorder_ && recording_)
      recorder_->record_event(now_s() - recording_t0_.load(), std::string(spec.type), m.raw.dump(-1, ' ', false, json::error_handler_t::replace));
  }
  run(m, epoch, std::move(done));
}

// ---------------------------------------------------------------------------------------------
// The handlers. Each returns the reply's own fields, or throws (CommandError with its code,
// std::out_of_range for an unknown id, std::invalid_argument for a bad value).

struct Station::Commands {
  Station& s;
  std::string_view type;
  std::uint64_t epoch;
  api::InputTiming timing = {};  // the server's judgement of a motion input (server/input_clock.hpp)

  // --- answered by the server over the WebSocket; alone (`telearm script`) there is one operator
  json operator()(const api::Hello&) { return {{"welcome", s.welcome()}}; }
  json operator()(const api::Heartbeat&) { return json::object(); }
  json operator()(const api::Lease&) { return json::object(); }
  // Never reaches a handler: handle_async takes it first, and the script runner its own two.
  json operator()(const api::Estop&) { throw std::logic_error("estop reached the command handlers"); }
  json operator()(const api::Wait&) { throw std::invalid_argument("wait: only `telearm script` knows this message"); }
  json operator()(const api::WaitUntil&) { throw std::invalid_argument("wait_until: only `telearm script` knows this message"); }

  // --- the device thread ---------------------------------------------------------------------
  json operator()(const api::Reset&) {
    std::lock_guard lock(s.device_mu_);
    if (epoch != s.estop_epoch_.load()) voided(type);  // queued behind another device command: an e-stop may have come
    const StationState state = s.snapshot().state;
    // The latch counts even before the loop's next snapshot shows ESTOP (an e-stop just now).
    if (!s.estop_latched_.load() && state != StationState::estop && state != StationState::link_lost)
      throw CommandError(api::ErrorCode::bad_state, fmt::format("reset leaves ESTOP or LINK_LOST; the station is {}", to_string(state)));
    const BackendResult r = s.backend_->reset();
    bool overtaken = false;
    {
      std::lock_guard e(s.estop_mu_);
      overtaken = s.estop_epoch_.load() != epoch;
      if (!overtaken && r.ok) s.estop_latched_ = false;
    }
    if (overtaken) {
      // An e-stop came while the device was resetting: it stands. The device may have seen
      // RESET after ESTOP (or a retransmitted RESET), so it is sent ESTOP again, from here, in
      // order before any later device command.
      s.backend_->estop();
      voided(type);
    }
    device_result(r, "reset");
    s.wait_for([](const StationSnapshot& x) { return x.state != StationState::estop; }, std::chrono::milliseconds(500));
    return json::object();
  }
  json operator()(const api::Arm&) {
    std::lock_guard lock(s.device_mu_);
    if (epoch != s.estop_epoch_.load()) voided(type);
    const StationState state = s.snapshot().state;
    if (s.estop_latched_ || state == StationState::estop)
      throw CommandError(api::ErrorCode::bad_state, "the station is in ESTOP: reset it first (reset never arms)");
    if (state == StationState::connecting || s.backend_->status().device == DeviceStatus::disconnected)
      throw CommandError(api::ErrorCode::bad_state, fmt::format("the device is not connected ({})", s.backend_->last_error()));
    s.post_stop();  // no motion input survives into the armed state
    const BackendResult r = s.backend_->arm();
    if (s.estop_epoch_.load() != epoch) {
      s.backend_->estop();  // the device may have taken ARM after the ESTOP: e-stop it again
      voided(type);
    }
    device_result(r, "arm");
    // Reply once the control loop runs armed, so the next message (a motion) is accepted.
    s.wait_for([](const StationSnapshot& x) { return x.state == StationState::armed || x.state == StationState::hold || x.state == StationState::moving; },
               std::chrono::milliseconds(500));
    return json::object();
  }
  json operator()(const api::Disarm&) {
    s.post_stop();
    std::lock_guard lock(s.device_mu_);
    if (epoch != s.estop_epoch_.load()) voided(type);
    device_result(s.backend_->disarm(), "disarm");
    return json::object();
  }
  static void device_result(const BackendResult& r, std::string_view what) {
    if (!r.ok) throw CommandError(api::ErrorCode::device, fmt::format("{}: {}", what, r.message));
  }

  // --- mode and motion -------------------------------------------------------------------------
  json operator()(const api::SetMode& c) {
    const Mode mode = mode_from(c.mode);
    Mode previous;
    {
      std::lock_guard lock(s.inbox_mu_);
      if (epoch != s.estop_epoch_.load()) voided(type);
      previous = s.inbox_.mode;
      s.inbox_.mode = mode;
      if ((previous == Mode::trajectory || previous == Mode::planned) && mode != previous) s.inbox_.play = Inbox::PlayCommand::stop;
    }
    if ((previous == Mode::constrained) != (mode == Mode::constrained)) {
      std::lock_guard lock(s.scene_mu_);
      s.scene_changed();
    }
    return json::object();
  }
  json operator()(const api::Stop&) {
    s.post_stop();
    return json::object();
  }
  json operator()(const api::Gripper& c) {
    std::lock_guard lock(s.inbox_mu_);
    if (epoch != s.estop_epoch_.load()) voided(type);
    s.inbox_.gripper_open = c.open;
    return json::object();
  }
  json operator()(const api::JointTarget& c) {
    motion::OperatorInput in = input(motion::InputKind::joint_target);
    for (std::size_t i = 0; i < c.deg.size(); ++i) {
      s.check_joint_deg("joint_target", i, c.deg[i]);
      in.joints[i] = c.deg[i] * kDeg;
    }
    return post(in);
  }
  json operator()(const api::JointJog& c) {
    motion::OperatorInput in = input(motion::InputKind::joint_jog);
    for (std::size_t i = 0; i < c.deg_s.size(); ++i) in.joints[i] = c.deg_s[i] * kDeg * speed_scale();  // |v| <= 360 by the registry
    return post(in);
  }
  json operator()(const api::ToolPose& c) {
    motion::OperatorInput in = input(motion::InputKind::tool_pose);
    in.T_base_tool.linear() = rotation_deg(c.zyx_deg);
    in.T_base_tool.translation() = eig(c.position_mm);  // within ±10 m by the registry
    return post(in);
  }
  json operator()(const api::ToolTwist& c) {
    const Eigen::Vector3d lin = eig(c.linear_mm_s), ang = eig(c.angular_deg_s);
    if (lin.norm() > 1000 || ang.norm() > 360)
      throw std::invalid_argument(fmt::format("tool_twist: expected at most 1000 mm/s and 360 deg/s, got {:.1f} mm/s and {:.1f} deg/s", lin.norm(), ang.norm()));
    motion::OperatorInput in = input(motion::InputKind::tool_twist);
    in.linear_mm_s = lin * speed_scale();
    in.angular_rad_s = ang * kDeg * speed_scale();
    in.twist_in_tool_frame = c.frame == api::TwistFrame::tool;
    return post(in);
  }
  motion::OperatorInput input(motion::InputKind kind) const {
    motion::OperatorInput in;
    in.t_s = s.now_s();
    in.kind = kind;
    in.stale_after_s = timing.stale_after_s;
    return in;
  }
  // The server's latency rule (server/input_clock.hpp), bounded again here, times the browser's
  // motion scale (input_scale).
  double speed_scale() const {
    double browser = 1;
    {
      std::lock_guard lock(s.inbox_mu_);
      browser = s.inbox_.scale[static_cast<std::size_t>(InputSource::browser)];
    }
    return std::clamp(timing.speed_scale, 0.25, 1.0) * browser;
  }

  // --- input sources (docs/input.md; the control loop's side: station_input.cpp) ---------------
  static InputSource source_of(api::InputSourceName n) { return static_cast<InputSource>(static_cast<int>(n)); }
  json operator()(const api::InputSelect& c) {
    const InputSource src = source_of(c.source);
    if (!s.inputs_.available(src))
      throw CommandError(api::ErrorCode::bad_state, fmt::format("input_select: no {} was given to telearm run (--{} ...)", to_string(src), to_string(src)));
    s.post_stop();  // no browser input held from before survives the change
    {
      std::lock_guard lock(s.inbox_mu_);
      if (epoch != s.estop_epoch_.load()) voided(type);
      s.inbox_.source = src;
      if (src == InputSource::leader)
        s.inbox_.mapping = c.mapping.value_or(api::InputMapping::absolute) == api::InputMapping::absolute ? input::JointFollower::Mapping::absolute
                                                                                                       : input::JointFollower::Mapping::relative;
      if (src == InputSource::imu || src == InputSource::phone)
        s.inbox_.device_mapping = c.mapping.value_or(api::InputMapping::orientation) == api::InputMapping::tilt ? input::OrientationMapping::tilt
                                                                                                             : input::OrientationMapping::orientation;
      s.inbox_.clutch_request += 1;  // disengaged: the new source engages only when asked
      s.inbox_.clutch_engage = false;
    }
    return json::object();
  }
  json operator()(const api::Clutch& c) {
    InputSource src;
    std::uint64_t request;
    {
      std::lock_guard lock(s.inbox_mu_);
      src = s.inbox_.source;
    }
    if (c.engaged) {
      s.require_armed(type);
      if (src == InputSource::browser)
        throw CommandError(api::ErrorCode::bad_state, "clutch: the browser has no clutch (its jogs move while a key or button is held); select a device source first");
      if (src == InputSource::phone)
        throw CommandError(api::ErrorCode::bad_state, "clutch: the phone's clutch is its hold-to-move button (input_sample deadman)");
    }
    {
      std::lock_guard lock(s.inbox_mu_);
      if (epoch != s.estop_epoch_.load()) voided(type);
      request = ++s.inbox_.clutch_request;
      s.inbox_.clutch_engage = c.engaged;
    }
    if (s.options_.manual_loop) return json::object();  // no loop to wait for (tests step it)
    // The loop takes the references (or refuses) at its next cycle: answer with what it did.
    s.wait_for([request](const StationSnapshot& x) { return x.input_clutch_seen >= request; }, std::chrono::milliseconds(1000));
    const StationSnapshot snap = s.snapshot();
    if (c.engaged && !(snap.input_engaged && snap.input_clutch_seen >= request))
      throw CommandError(api::ErrorCode::bad_state, fmt::format("clutch: {}", snap.input_clutch_seen >= request ? std::string(snap.input_reason.data())
                                                                                                            : std::string("the control loop did not answer")));
    return {{"status", input::to_string(snap.input_status)}};
  }
  json operator()(const api::InputScale& c) {
    std::lock_guard lock(s.inbox_mu_);
    if (epoch != s.estop_epoch_.load()) voided(type);
    s.inbox_.scale[static_cast<std::size_t>(source_of(c.source))] = c.scale;  // within the registry's range
    return json::object();
  }
  json operator()(const api::InputSample& c) {
    if (epoch != s.estop_epoch_.load()) voided(type);
    input::OrientationSample o;
    o.q_ref_device = Eigen::Quaterniond(c.orientation_wxyz[0], c.orientation_wxyz[1], c.orientation_wxyz[2], c.orientation_wxyz[3]);
    o.deadman = c.deadman;
    s.inputs_.publish(InputSource::phone, o);
    return json::object();
  }
  // Motion inputs need the armed station, the browser as the source, and the mode that takes them.
  json post(motion::OperatorInput& in) {
    s.require_armed(type);
    s.require_browser_drives(type);
    Mode mode;
    {
      std::lock_guard lock(s.inbox_mu_);
      mode = s.inbox_.mode;
    }
    const bool joint_input = in.kind == motion::InputKind::joint_target || in.kind == motion::InputKind::joint_jog;
    if (mode == Mode::trajectory)
      throw CommandError(api::ErrorCode::bad_state, fmt::format("{}: the trajectory mode drives the arm; stop it or change the mode first", type));
    if (mode == Mode::planned)
      throw CommandError(api::ErrorCode::bad_state,
                         fmt::format("{}: the planned mode takes joint_target, tool_pose and play (planned around obstacles); jog in the direct or inverse mode", type));
    if (joint_input != (mode == Mode::direct))
      throw CommandError(api::ErrorCode::bad_state, fmt::format("{} needs the {} mode (the station is in {})", type,
                                                                joint_input ? "direct" : "inverse, restricted or constrained", to_string(mode)));
    in.refuse_out_of_reach = mode == Mode::inverse;
    s.post_input(in, epoch);
    return json::object();
  }

  // --- scene and grasping (under scene_mu_; every change publishes the scene) -------------------
  json operator()(const api::SceneSet& c) {
    Scene next = Scene::from_json(c.scene, "scene_set: scene");
    std::lock_guard lock(s.scene_mu_);
    if (!s.grasped_id_.empty() && !next.find(s.grasped_id_)) drop_grasp();
    s.scene_ = std::move(next);
    s.scene_changed();
    return json::object();
  }
  json operator()(const api::SceneAdd& c) {
    SceneItem item = Scene::item_from_json(c.item, "scene_add: item");
    std::lock_guard lock(s.scene_mu_);
    json reply = {{"item_id", s.scene_.add(std::move(item))}};
    s.scene_changed();
    return reply;
  }
  json operator()(const api::SceneUpdate& c) {
    SceneItem item = Scene::item_from_json(c.item, fmt::format("scene_update \"{}\": item", c.item_id));
    std::lock_guard lock(s.scene_mu_);
    if (c.item_id == s.grasped_id_) throw CommandError(api::ErrorCode::bad_state, fmt::format("scene_update: \"{}\" is grasped; release it first", c.item_id));
    s.scene_.update(c.item_id, std::move(item));
    s.scene_changed();
    return json::object();
  }
  json operator()(const api::SceneRemove& c) {
    std::lock_guard lock(s.scene_mu_);
    s.scene_.remove(c.item_id);
    if (c.item_id == s.grasped_id_) drop_grasp();
    s.scene_changed();
    return json::object();
  }
  json operator()(const api::Grasp& c) {
    const std::string want = c.item_id.value_or("");
    std::lock_guard lock(s.scene_mu_);
    if (!s.grasped_id_.empty()) throw CommandError(api::ErrorCode::bad_state, fmt::format("grasp: already holding \"{}\"", s.grasped_id_));
    const Eigen::Isometry3d T_tool = iso(s.snapshot().T_base_tool_commanded);
    SceneItem* best = nullptr;
    double best_d = INFINITY;
    for (const SceneItem& it : s.scene_.items()) {
      if (it.kind != SceneItemKind::object || (!want.empty() && it.id != want)) continue;
      const double d = (it.object.T_base_object.translation() - T_tool.translation()).norm();
      if (d < best_d) {
        best_d = d;
        best = s.scene_.find(it.id);
      }
    }
    if (!best) throw std::out_of_range(want.empty() ? "grasp: the scene has no objects" : fmt::format("grasp: no object with id \"{}\"", want));
    if (!s.coupling_.grasp(best->object, T_tool, s.options_.grasp_distance_mm))
      throw CommandError(api::ErrorCode::bad_state,
                         fmt::format("grasp: \"{}\" is {:.1f} mm from the tool; come within {:.0f} mm", best->id, best_d, s.options_.grasp_distance_mm));
    s.grasped_id_ = best->id;
    s.T_tool_grasped_ = T_tool.inverse() * best->object.T_base_object;
    s.scene_changed();
    return {{"grasped", s.grasped_id_}};
  }
  json operator()(const api::Release&) {
    std::lock_guard lock(s.scene_mu_);
    if (s.grasped_id_.empty()) throw CommandError(api::ErrorCode::bad_state, "release: nothing is grasped");
    SceneItem* it = s.scene_.find(s.grasped_id_);
    if (it) s.coupling_.release(it->object, iso(s.snapshot().T_base_tool_commanded));
    json reply = {{"released", s.grasped_id_}};
    s.grasped_id_.clear();
    s.scene_changed();
    return reply;
  }
  void drop_grasp() {  // with scene_mu_ held: the grasped object is gone
    s.coupling_ = motion::GraspCoupling{};
    s.grasped_id_.clear();
  }

  // --- waypoints and playback ------------------------------------------------------------------
  json operator()(const api::Pause&) { return play_command(Inbox::PlayCommand::pause); }
  json operator()(const api::Resume&) { return play_command(Inbox::PlayCommand::resume); }
  json play_command(Inbox::PlayCommand p) {
    std::lock_guard lock(s.inbox_mu_);
    if (epoch != s.estop_epoch_.load()) voided(type);
    s.inbox_.play = p;
    return json::object();
  }
  json operator()(const api::WaypointsClear&) {
    std::lock_guard lock(s.waypoints_mu_);
    s.waypoints_.clear();
    return waypoints_reply();
  }
  json operator()(const api::WaypointAdd& c) {
    const StationSnapshot snap = s.snapshot();
    Waypoint w;
    w.joint = c.space == api::Space::joint;
    w.q_rad.assign(snap.q_commanded_rad.begin(), snap.q_commanded_rad.begin() + s.dof_);
    w.T = iso(snap.T_base_tool_commanded);
    std::lock_guard lock(s.waypoints_mu_);
    s.waypoints_.push_back(std::move(w));
    return waypoints_reply();
  }
  json operator()(const api::WaypointsSet& c) {
    const std::size_t n = static_cast<std::size_t>(s.dof_);
    std::vector<Waypoint> next;
    for (std::size_t k = 0; k < c.waypoints.size(); ++k) {  // 1..1000 items by the registry
      JsonFields wf(c.waypoints[k], fmt::format("waypoints_set: waypoints[{}]", k));
      Waypoint w;
      if (wf.has("deg")) {
        const std::vector<double> d = wf.numbers("deg", n);
        for (std::size_t i = 0; i < n; ++i) {
          s.check_joint_deg(wf.where(), i, d[i]);
          w.q_rad.push_back(d[i] * kDeg);
        }
      } else {
        w.joint = false;
        const Eigen::Vector3d p = wf.vec3("position_mm"), a = wf.vec3("zyx_deg");
        w.T.linear() = rotation_from_zyx({a[0] * kDeg, a[1] * kDeg, a[2] * kDeg});
        w.T.translation() = p;
      }
      wf.finish();
      next.push_back(std::move(w));
    }
    std::lock_guard lock(s.waypoints_mu_);
    s.waypoints_ = std::move(next);
    return waypoints_reply();
  }
  json waypoints_reply() const {  // with waypoints_mu_ held
    json list = json::array();
    for (const Waypoint& w : s.waypoints_) {
      if (!w.joint) {
        list.push_back(pose_json(w.T));
        continue;
      }
      json d = json::array();
      for (double q : w.q_rad) d.push_back(q / kDeg);
      list.push_back({{"deg", d}});
    }
    return {{"waypoints", list}};
  }
  // Builds the plan here (allocates) and hands it to the control loop.
  json operator()(const api::Play& c) {
    const StationSnapshot snap = s.snapshot();
    auto plan = std::make_shared<Plan>();
    {
      std::lock_guard lock(s.waypoints_mu_);
      if (s.waypoints_.empty()) throw CommandError(api::ErrorCode::bad_state, "play: no waypoints (waypoint_add or waypoints_set first)");
      const bool task = !s.waypoints_.front().joint;
      for (const Waypoint& w : s.waypoints_)
        if (w.joint == task) throw CommandError(api::ErrorCode::bad_state, "play: mixing joint and task waypoints; use one kind per trajectory");
      // "space" names the kind of waypoints to play (the UI's selector); it must match them.
      if (c.space && (*c.space == api::Space::task) != task) {
        const char* want = *c.space == api::Space::task ? "task" : "joint";
        throw CommandError(api::ErrorCode::bad_state,
                           fmt::format("play: \"space\" is {}, but the waypoints are {} waypoints; add {} waypoints or play with \"space\":\"{}\"", want,
                                       task ? "task" : "joint", want, task ? "task" : "joint"));
      }
      plan->count = static_cast<int>(s.waypoints_.size());
      if (task) task_plan(*plan, snap);
      else joint_plan(*plan, snap);
    }
    s.start_plan(type, std::move(plan), c.speed, epoch);
    return json::object();
  }
  void joint_plan(Plan& plan, const StationSnapshot& snap) const {  // with waypoints_mu_ held
    const int dof = s.dof_;
    plan.kind = Plan::Kind::joint;
    Eigen::VectorXd from(dof), vmax, amax;
    for (int i = 0; i < dof; ++i) from[i] = snap.q_commanded_rad[static_cast<std::size_t>(i)];
    playback_limits(s.model_, s.options_.limits, vmax, amax);
    double t = 0;
    for (const Waypoint& w : s.waypoints_) {
      Eigen::VectorXd to(dof);
      for (int i = 0; i < dof; ++i) to[i] = w.q_rad[static_cast<std::size_t>(i)];
      plan.joint_moves.emplace_back(from, to, vmax, amax, motion::Profile::trapezoidal);
      plan.start_s.push_back(t);
      t += plan.joint_moves.back().duration();
      from = to;
    }
    plan.duration_s = t;
  }
  void task_plan(Plan& plan, const StationSnapshot& snap) const {  // with waypoints_mu_ held
    plan.kind = Plan::Kind::task;
    Eigen::Isometry3d from = iso(snap.T_base_tool_commanded);
    const double v = s.options_.playback_speed_mm_s, w = s.options_.playback_angular_deg_s * kDeg;
    std::vector<Eigen::Quaterniond> orientations = {Eigen::Quaterniond(from.linear())};
    double t = 0;
    for (const Waypoint& wp : s.waypoints_) {
      plan.task_lines.emplace_back(from, wp.T, v, 2 * v, w, 2 * w);
      plan.start_s.push_back(t);
      t += plan.task_lines.back().duration();
      from = wp.T;
      orientations.emplace_back(wp.T.linear());
    }
    if (orientations.size() > 2) plan.orientation.emplace(std::move(orientations));
    plan.duration_s = t;
  }

  // --- recording and replay (replay, sessions: the storage thread) -----------------------------
  json operator()(const api::Record& c) {
    std::lock_guard lock(s.recorder_mu_);
    if (!s.recorder_) throw CommandError(api::ErrorCode::bad_state, "record: this station has no recording database (--db FILE)");
    if (c.action == api::RecordAction::start) {
      if (s.recording_) throw CommandError(api::ErrorCode::bad_state, fmt::format("record: already recording session {}", s.recording_session_.load()));
      s.recording_t0_ = s.now_s();
      s.transitions_recorded_ = s.snapshot().transition_count;  // earlier changes are not this session's
      s.recording_session_ = s.recorder_->begin_session(s.model_.name(), s.options_.robot.empty() ? s.backend_->describe() : s.options_.robot, c.note);
      s.recording_ = true;
      return {{"session", s.recording_session_.load()}};
    }
    if (!s.recording_) throw CommandError(api::ErrorCode::bad_state, "record: not recording");
    s.record_transitions_locked(s.snapshot());  // the changes up to now belong to this session
    s.recording_ = false;
    s.recorder_->flush();
    return {{"session", s.recording_session_.load()}};
  }
  json operator()(const api::Sessions&) {
    if (s.options_.recording_db.empty()) return {{"sessions", json::array()}};
    flush_recorder();
    RecordingStore store(s.options_.recording_db);
    json list = json::array();
    for (const SessionInfo& i : store.sessions())
      list.push_back({{"id", i.id}, {"started_utc", i.started_utc}, {"samples", i.samples}, {"events", i.events}, {"duration_s", i.duration_s},
                      {"note", i.note}, {"model", i.model}, {"robot", i.robot}});
    return {{"sessions", list}};
  }
  // Loads the session here (SQLite), then hands the plan to the loop.
  json operator()(const api::Replay& c) {
    if (s.options_.recording_db.empty()) throw CommandError(api::ErrorCode::bad_state, "replay: this station has no recording database (--db FILE)");
    flush_recorder();
    RecordingStore store(s.options_.recording_db);
    const std::vector<RecordedSample> samples = store.samples(c.session);  // throws std::invalid_argument naming the known ids
    if (samples.size() < 2) throw CommandError(api::ErrorCode::bad_state, fmt::format("replay: session {} has {} samples", c.session, samples.size()));
    if (samples.front().dof != s.dof_)
      throw CommandError(api::ErrorCode::bad_state, fmt::format("replay: session {} has {} joints, the model {}", c.session, samples.front().dof, s.dof_));
    auto plan = std::make_shared<Plan>();
    plan->kind = Plan::Kind::recorded;
    // Start from where the arm is: the first sample is reached by a joint move first.
    const double t_first = samples.front().t_s;
    for (const RecordedSample& r : samples) {
      plan->sample_t.push_back(r.t_s - t_first);
      std::array<double, kMaxDof> q{};
      for (int i = 0; i < s.dof_; ++i)
        q[static_cast<std::size_t>(i)] = std::clamp(r.q_commanded_rad[static_cast<std::size_t>(i)], s.servo_->lower(i), s.servo_->upper(i));
      plan->sample_q.push_back(q);
    }
    plan->duration_s = plan->sample_t.back();
    plan->count = static_cast<int>(samples.size());
    s.start_plan(type, std::move(plan), c.speed, epoch);
    return json::object();
  }
  void flush_recorder() {
    std::lock_guard lock(s.recorder_mu_);
    if (s.recorder_) s.recorder_->flush();
  }

  // --- calibration (calibration_save: the storage thread) --------------------------------------
  json operator()(const api::CalibrationGet&) {
    std::lock_guard lock(s.calib_mu_);
    return {{"calibration", s.calibration_.to_json()}, {"procedure", pending()},
            {"save_path", s.options_.calibration_path.empty() ? json(nullptr) : json(s.options_.calibration_path)}};
  }
  json operator()(const api::CalibrationClear& c) {
    std::lock_guard lock(s.calib_mu_);
    s.calib_proc_.clear(c.joint);
    return {{"procedure", pending()}};
  }
  json operator()(const api::CalibrationRecord& c) { return record_reference(c.joint, c.ref_deg, c.servo_deg, false); }
  // v1's calibration_record_offset sets the offset from this one reference alone.
  json operator()(const api::CalibrationRecordOffset& c) { return record_reference(c.joint, c.ref_deg, c.servo_deg, true); }
  json record_reference(int joint, double ref_deg, std::optional<double> servo_deg, bool offset_only) {
    const int ch = s.calibration_.joints[static_cast<std::size_t>(joint)].servo_channel;
    if (ch < 0) throw std::invalid_argument(fmt::format("{}: joint {} has no servo (a virtual joint held at 0)", type, joint));
    if (!servo_deg) {
      // The angle the device is driving the joint's servo to now (the operator has jogged the
      // joint to the reference pose).
      const StationSnapshot snap = s.snapshot();
      const bool driving = snap.backend.outputs_on && (snap.backend.device == DeviceStatus::armed || snap.backend.device == DeviceStatus::disarmed);
      if (!driving || snap.backend.current_us[static_cast<std::size_t>(ch)] <= 0)
        throw CommandError(api::ErrorCode::bad_state,
                           fmt::format("{}: the device is not driving joint {}'s servo (channel {}) now; arm, jog the joint to the "
                                       "reference pose and record again, or give \"servo_deg\"",
                                       type, joint, ch));
      servo_deg = s.calibration_.servo_deg_from_pulse(snap.backend.current_us[static_cast<std::size_t>(ch)]);
    }
    std::lock_guard lock(s.calib_mu_);
    if (offset_only) s.calib_proc_.clear(joint);
    const JointCalibrationFit fit = s.calib_proc_.record(joint, ref_deg * kDeg, *servo_deg);
    json r = {{"procedure", pending()}, {"fit", to_json(fit)}, {"servo_deg", *servo_deg}};
    if (fit.reversed) r["note"] = fmt::format("joint {} turns the other way than the calibration said: its sign is now {}", joint, fit.sign);
    return r;
  }
  json pending() const {  // with calib_mu_ held
    json j = s.calib_proc_.to_json();
    j["changed"] = s.calib_proc_.changed();
    return j;
  }
  // --- planning (the planner thread; station_planning.cpp) -------------------------------------
  json operator()(const api::PlanPath& c) { return s.plan_command(c, type, epoch); }
  json operator()(const api::Execute&) { return s.execute_command(type, epoch); }
  json operator()(const api::IkBranches& c) { return s.ik_branches_command(c); }
  json operator()(const api::CspaceSlice& c) { return s.cspace_slice_command(c); }

  json operator()(const api::CalibrationSave&) {
    if (s.options_.calibration_path.empty())
      throw CommandError(api::ErrorCode::bad_state, "calibration_save: this station has no calibration file to write (start it with --calibration-out FILE)");
    Calibration next;
    {
      std::lock_guard lock(s.calib_mu_);
      next = s.calib_proc_.calibration();
    }
    try {
      save_calibration(next, s.options_.calibration_path);
    } catch (const std::runtime_error& e) {
      throw CommandError(api::ErrorCode::device, fmt::format("calibration_save: {}", e.what()));
    }
    return {{"path", s.options_.calibration_path},
            {"note", fmt::format("saved; the running station keeps its calibration until it is started again with --calibration {}", s.options_.calibration_path)}};
  }
};

void Station::run(const api::Message& m, std::uint64_t epoch, std::function<void(json)> done) {
  const api::MessageSpec& spec = *m.spec;
  api::Runs runs = spec.runs;
  // The planned mode: a tool pose, a joint target or playback is planned around the scene first.
  bool planned_motion = false;
  if (m.is<api::ToolPose>() || m.is<api::JointTarget>() || m.is<api::Play>()) {
    std::lock_guard lock(inbox_mu_);
    planned_motion = inbox_.mode == Mode::planned;
  }
  if (planned_motion) runs = api::Runs::planner;
  JobThread* jobs = runs == api::Runs::device ? device_jobs_.get() : runs == api::Runs::storage ? storage_jobs_.get()
                  : runs == api::Runs::planner ? planner_jobs_.get() : nullptr;
  if (!jobs) return done(reply_from(m.id, [&] { return std::visit(Commands{*this, spec.type, epoch, m.timing}, m.command); }));
  // Slow work goes to its own thread (the message was checked when it was decoded, so a bad one
  // was answered at once and never queued); the reply follows from there.
  auto shared_done = std::make_shared<std::function<void(json)>>(std::move(done));
  const bool queued = jobs->post([this, m, epoch, shared_done, planned_motion](bool run) {
    if (!run) {
      (*shared_done)(reply_from(m.id, [&]() -> json { throw CommandError(api::ErrorCode::busy, fmt::format("{}: the station is stopping", m.type())); }));
      return;
    }
    // Planning takes time: an e-stop that came while this waited in the queue voids it.
    if ((m.spec->runs == api::Runs::planner || planned_motion) && epoch != estop_epoch_.load() && !m.spec->read_only) {
      (*shared_done)(reply_from(m.id, [&]() -> json { voided(m.type()); }));
      return;
    }
    (*shared_done)(reply_from(m.id, [&] {
      if (!planned_motion) return std::visit(Commands{*this, m.type(), epoch, m.timing}, m.command);
      if (const auto* play = std::get_if<api::Play>(&m.command)) return plan_waypoints(*play, m.type(), epoch);
      return plan_and_go(m.command, m.type(), epoch);
    }));
  });
  if (!queued)
    (*shared_done)(reply_from(m.id, [&]() -> json {
      throw CommandError(api::ErrorCode::busy, fmt::format("{}: {} commands are already waiting (or the station is stopping); try again", spec.type, kMaxQueuedJobs));
    }));
}

void Station::check_joint_deg(std::string_view where, size_t joint, double deg, std::string_view field) const {
  const double lo = servo_->lower(static_cast<int>(joint)) / kDeg, hi = servo_->upper(static_cast<int>(joint)) / kDeg;
  if (deg < lo - 1e-6 || deg > hi + 1e-6)
    throw std::invalid_argument(fmt::format("{}: \"{}\"[{}] = {} is outside the joint's range [{:.2f}, {:.2f}] deg", where, field, joint, deg, lo, hi));
}

void Station::require_armed(std::string_view type) const {
  // The latch counts before the loop's next snapshot shows ESTOP (an e-stop just now).
  const StationState state = estop_latched_.load() ? StationState::estop : snapshot().state;
  if (state != StationState::armed && state != StationState::hold && state != StationState::moving)
    throw CommandError(api::ErrorCode::bad_state, fmt::format("{}: the station is {}; arm it first", type, to_string(state)));
}

void Station::start_plan(std::string_view type, std::shared_ptr<Plan> plan, double speed, std::uint64_t epoch, Mode mode) {
  require_armed(type);
  require_browser_drives(type);
  {
    std::lock_guard lock(planned_mu_);
    started_checked_ = plan && plan->checked ? plan : nullptr;
  }
  std::lock_guard lock(inbox_mu_);
  if (epoch != estop_epoch_.load()) voided(type);
  inbox_.mode = mode;
  inbox_.has_input = false;
  inbox_.plan = std::move(plan);
  inbox_.play = Inbox::PlayCommand::start;
  inbox_.play_speed = speed;
}

}  // namespace telearm::station
