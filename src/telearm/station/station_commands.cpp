// station_commands.cpp — every message the Station handles (docs/api.md), routed by the message
// registry (src/telearm/api): the e-stop path, the epoch that voids what came before an e-stop,
// the device and storage threads' commands, motion, scene, trajectories, recording, calibration.
#include "telearm/station/station.hpp"

#include "telearm/api/messages.hpp"
#include "telearm/station/json_fields.hpp"
#include "telearm/station/recorder.hpp"
#include "telearm/station/station_internal.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <future>
#include <cmath>
#include <stdexcept>

namespace telearm::station {

using nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace detail;

json Station::handle(const json& message) {
  std::promise<json> reply;
  std::future<json> f = reply.get_future();
  handle_async(message, estop_epoch_.load(), [&reply](json r) { reply.set_value(std::move(r)); });
  return f.get();  // every path calls done exactly once (JobThread answers cancelled jobs too)
}

void Station::handle_async(const json& message, std::uint64_t epoch, std::function<void(json)> done) {
  json id = nullptr;
  if (message.is_object() && message.contains("id")) id = message["id"];
  std::string type;
  const json parsed = reply_from(id, [&]() -> json {
    if (!message.is_object()) throw std::invalid_argument(fmt::format("expected a JSON object with a \"type\", got {}", message.type_name()));
    const auto t = message.find("type");
    if (t == message.end() || !t->is_string()) throw std::invalid_argument("expected a string field \"type\" (docs/api.md lists the messages)");
    type = t->get<std::string>();
    return json::object();
  });
  if (type.empty()) return done(parsed);

  const api::MessageSpec* spec = api::find(type);
  if (!spec)
    return done(reply_from(id, [&]() -> json {
      throw std::invalid_argument(fmt::format("unknown message type \"{}\" (docs/api.md lists the messages)", type));
    }));
  if (spec->runs == api::Runs::script)
    return done(reply_from(id, [&]() -> json { throw std::invalid_argument(fmt::format("{}: only `telearm script` knows this message", type)); }));

  // The e-stop is accepted whatever else the message holds (extra fields, any id): refusing it
  // over a detail would leave the arm moving. Its reply comes when the device has answered.
  if (spec->runs == api::Runs::urgent) {
    auto shared_done = std::make_shared<std::function<void(json)>>(std::move(done));
    estop_now([id, shared_done](bool ok, const std::string& why) {
      json r = {{"type", "reply"}, {"ok", ok}, {"latched", true}};
      if (!ok) {
        r["code"] = "device";
        r["error"] = why;
      }
      if (!id.is_null()) r["id"] = id;
      (*shared_done)(std::move(r));
    });
    return;
  }
  if (epoch != estop_epoch_.load() && !spec->read_only) return done(reply_from(id, [&]() -> json { voided(type); }));
  // Every field by the registry: names, kinds, ranges (the handlers then read valid fields).
  if (json bad = reply_from(id, [&]() -> json {
        api::check(*spec, message, dof_);
        return json::object();
      });
      !bad["ok"].get<bool>())
    return done(std::move(bad));

  // What the operator did, while recording (motion inputs are in the samples already).
  if (type == "arm" || type == "disarm" || type == "reset" || type == "mode" || type == "stop" || type.rfind("scene_", 0) == 0 ||
      type == "grasp" || type == "release" || type == "play" || type == "replay") {
    std::lock_guard lock(recorder_mu_);
    if (recorder_ && recording_) recorder_->record_event(now_s() - recording_t0_.load(), type, message.dump(-1, ' ', false, json::error_handler_t::replace));
  }

  // Slow work goes to its own thread (the fields were checked above, so a bad message is
  // answered at once and never queued); the reply follows from there.
  const bool device = spec->runs == api::Runs::device;
  if (device || spec->runs == api::Runs::storage) {
    auto shared_done = std::make_shared<std::function<void(json)>>(std::move(done));
    const bool queued = (device ? device_jobs_ : storage_jobs_)->post([this, id, type, message, epoch, shared_done](bool run) {
      if (!run) {
        (*shared_done)(reply_from(id, [&]() -> json { throw CommandError("busy", fmt::format("{}: the station is stopping", type)); }));
        return;
      }
      (*shared_done)(reply_from(id, [&] { return device_command_or_storage(type, message, epoch); }));
    });
    if (!queued)
      (*shared_done)(reply_from(id, [&]() -> json {
        throw CommandError("busy", fmt::format("{}: {} commands are already waiting (or the station is stopping); try again", type, kMaxQueuedJobs));
      }));
    return;
  }
  done(reply_from(id, [&] { return dispatch(type, message, epoch); }));
}

json Station::device_command(const std::string& type, std::uint64_t epoch) {
  auto device_result = [&](const BackendResult& r, const std::string& what) {
    if (!r.ok) throw CommandError("device", fmt::format("{}: {}", what, r.message));
  };
  if (type == "disarm") post_stop();
  std::lock_guard lock(device_mu_);
  // Queued behind another device command: an e-stop may have come meanwhile.
  if (epoch != estop_epoch_.load()) voided(type);
  if (type == "reset") {
    const StationState s = snapshot().state;
    // The latch counts even before the loop's next snapshot shows ESTOP (an e-stop just now).
    if (!estop_latched_.load() && s != StationState::estop && s != StationState::link_lost)
      throw CommandError("bad_state", fmt::format("reset leaves ESTOP or LINK_LOST; the station is {}", to_string(s)));
    const BackendResult r = backend_->reset();
    bool overtaken = false;
    {
      std::lock_guard e(estop_mu_);
      overtaken = estop_epoch_.load() != epoch;
      if (!overtaken && r.ok) estop_latched_ = false;
    }
    if (overtaken) {
      // An e-stop came while the device was resetting: it stands. The device may have seen
      // RESET after ESTOP (or a retransmitted RESET), so it is sent ESTOP again, from here, in
      // order before any later device command.
      backend_->estop();
      voided(type);
    }
    device_result(r, "reset");
    wait_for([](const StationSnapshot& x) { return x.state != StationState::estop; }, std::chrono::milliseconds(500));
    return json::object();
  }
  if (type == "arm") {
    const StationState s = snapshot().state;
    if (estop_latched_ || s == StationState::estop) throw CommandError("bad_state", "the station is in ESTOP: reset it first (reset never arms)");
    if (s == StationState::connecting || backend_->status().device == DeviceStatus::disconnected)
      throw CommandError("bad_state", fmt::format("the device is not connected ({})", backend_->last_error()));
    post_stop();  // no motion input survives into the armed state
    const BackendResult r = backend_->arm();
    if (estop_epoch_.load() != epoch) {
      backend_->estop();  // the device may have taken ARM after the ESTOP: e-stop it again
      voided(type);
    }
    device_result(r, "arm");
    // Reply once the control loop runs armed, so the next message (a motion) is accepted.
    wait_for([](const StationSnapshot& x) { return x.state == StationState::armed || x.state == StationState::hold || x.state == StationState::moving; },
             std::chrono::milliseconds(500));
    return json::object();
  }
  // disarm
  device_result(backend_->disarm(), "disarm");
  return json::object();
}

json Station::device_command_or_storage(const std::string& type, const json& m, std::uint64_t epoch) {
  if (type == "arm" || type == "disarm" || type == "reset") return device_command(type, epoch);
  return storage_command(type, m, epoch);
}

json Station::dispatch(const std::string& type, const json& m, std::uint64_t epoch) {
  JsonFields f(m, type, {"type", "id", "t_s"});
  if (type == "hello") {
    if (f.has("api")) f.number_in("api", 1, 1);  // optional, as the server's own hello
    f.finish();
    return {{"welcome", welcome()}};
  }
  if (type == "heartbeat" || type == "lease") {  // the server handles these; alone (script) there is one operator
    if (type == "lease") f.choice("action", {"take", "release"});
    f.finish();
    return json::object();
  }
  if (type == "mode") {
    const Mode mode = mode_from(f.choice("mode", kModes));
    f.finish();
    Mode previous;
    {
      std::lock_guard lock(inbox_mu_);
      if (epoch != estop_epoch_.load()) voided(type);
      previous = inbox_.mode;
      inbox_.mode = mode;
      if (previous == Mode::trajectory && mode != Mode::trajectory) inbox_.play = Inbox::PlayCommand::stop;
    }
    if ((previous == Mode::constrained) != (mode == Mode::constrained)) {
      std::lock_guard lock(scene_mu_);
      scene_changed();
    }
    return json::object();
  }
  if (type == "joint_target" || type == "joint_jog" || type == "tool_pose" || type == "tool_twist" || type == "stop" || type == "gripper")
    return motion_command(type, m, epoch);
  if (type.rfind("scene_", 0) == 0 || type == "grasp" || type == "release") return scene_command(type, m);
  if (type.rfind("waypoint", 0) == 0 || type == "play" || type == "pause" || type == "resume")
    return trajectory_command(type, m, epoch);
  if (type == "record") return recording_command(type, m);
  if (type.rfind("calibration_", 0) == 0) return calibration_command(type, m);
  throw std::invalid_argument(fmt::format("unknown message type \"{}\" (docs/api.md lists the messages)", type));
}

json Station::calibration_command(const std::string& type, const json& m) {
  std::lock_guard lock(calib_mu_);
  const auto pending = [&] {
    json j = calib_proc_.to_json();
    j["changed"] = calib_proc_.changed();
    return j;
  };
  if (type == "calibration_get") {
    JsonFields(m, type, {"type", "id", "t_s"}).finish();
    return {{"calibration", calibration_.to_json()}, {"procedure", pending()},
            {"save_path", options_.calibration_path.empty() ? json(nullptr) : json(options_.calibration_path)}};
  }
  JsonFields f(m, type, {"type", "id", "t_s"});
  const int joint = static_cast<int>(f.integer_in("joint", 0, dof_ - 1));
  if (type == "calibration_clear") {
    f.finish();
    calib_proc_.clear(joint);
    return {{"procedure", pending()}};
  }
  if (type != "calibration_record" && type != "calibration_record_offset")
    throw std::invalid_argument(fmt::format("unknown message type \"{}\" (docs/api.md lists the messages)", type));
  const double ref_deg = f.number_in("ref_deg", -360, 360);
  // Without servo_deg: the angle the device is driving the joint's servo to now (the operator
  // has jogged the joint to the reference pose).
  std::optional<double> servo_deg;
  if (f.has("servo_deg")) servo_deg = f.number_in("servo_deg", 0, 180);
  f.finish();
  const int ch = calibration_.joints[static_cast<size_t>(joint)].servo_channel;
  if (ch < 0) throw std::invalid_argument(fmt::format("{}: joint {} has no servo (a virtual joint held at 0)", type, joint));
  if (!servo_deg) {
    const StationSnapshot s = snapshot();
    const bool driving = s.backend.outputs_on && (s.backend.device == DeviceStatus::armed || s.backend.device == DeviceStatus::disarmed);
    if (!driving || s.backend.current_us[static_cast<size_t>(ch)] <= 0)
      throw CommandError("bad_state", fmt::format("{}: the device is not driving joint {}'s servo (channel {}) now; arm, jog the joint to the "
                                                  "reference pose and record again, or give \"servo_deg\"", type, joint, ch));
    servo_deg = calibration_.servo_deg_from_pulse(s.backend.current_us[static_cast<size_t>(ch)]);
  }
  // v1's calibration_record_offset sets the offset from this one reference alone.
  if (type == "calibration_record_offset") calib_proc_.clear(joint);
  const JointCalibrationFit fit = calib_proc_.record(joint, ref_deg * kDeg, *servo_deg);
  json r = {{"procedure", pending()}};
  r["fit"] = to_json(fit);
  r["servo_deg"] = *servo_deg;
  if (fit.reversed) r["note"] = fmt::format("joint {} turns the other way than the calibration said: its sign is now {}", joint, fit.sign);
  return r;
}

void Station::check_joint_deg(const std::string& where, size_t joint, double deg) const {
  const double lo = servo_->lower(static_cast<int>(joint)) / kDeg, hi = servo_->upper(static_cast<int>(joint)) / kDeg;
  if (deg < lo - 1e-6 || deg > hi + 1e-6)
    throw std::invalid_argument(fmt::format("{}: \"deg\"[{}] = {} is outside the joint's range [{:.2f}, {:.2f}] deg", where, joint, deg, lo, hi));
}

json Station::motion_command(const std::string& type, const json& m, std::uint64_t epoch) {
  JsonFields f(m, type, {"type", "id", "t_s"});
  const size_t n = static_cast<size_t>(dof_);
  motion::OperatorInput in;
  in.t_s = now_s();
  if (type == "stop") {
    f.finish();
    post_stop();
    return json::object();
  }
  if (type == "gripper") {
    const double open = f.number_in("open", 0, 1);
    f.finish();
    std::lock_guard lock(inbox_mu_);
    if (epoch != estop_epoch_.load()) voided(type);
    inbox_.gripper_open = open;
    return json::object();
  }
  if (type == "joint_target" || type == "joint_jog") {
    const std::vector<double> v = f.numbers(type == "joint_target" ? "deg" : "deg_s", n);
    f.finish();
    in.kind = type == "joint_target" ? motion::InputKind::joint_target : motion::InputKind::joint_jog;
    for (size_t i = 0; i < n; ++i) {
      if (type == "joint_target") {
        check_joint_deg("joint_target", i, v[i]);
      } else if (std::abs(v[i]) > 360) {
        throw std::invalid_argument(fmt::format("joint_jog: \"deg_s\"[{}] = {} exceeds 360 deg/s", i, v[i]));
      }
      in.joints[i] = v[i] * kDeg;
    }
  } else if (type == "tool_pose") {
    const Eigen::Vector3d p = f.vec3("position_mm"), a = f.vec3("zyx_deg");
    f.finish();
    if (p.cwiseAbs().maxCoeff() > 1e4) throw std::invalid_argument("tool_pose: \"position_mm\" components must be within ±10000 mm");
    in.kind = motion::InputKind::tool_pose;
    in.T_base_tool.linear() = rotation_from_zyx({a[0] * kDeg, a[1] * kDeg, a[2] * kDeg});
    in.T_base_tool.translation() = p;
  } else {
    const Eigen::Vector3d lin = f.vec3("linear_mm_s"), ang = f.vec3("angular_deg_s");
    const std::string frame = f.has("frame") ? f.choice("frame", {"base", "tool"}) : "base";
    f.finish();
    if (lin.norm() > 1000 || ang.norm() > 360) throw std::invalid_argument("tool_twist: at most 1000 mm/s and 360 deg/s");
    in.kind = motion::InputKind::tool_twist;
    in.linear_mm_s = lin;
    in.angular_rad_s = ang * kDeg;
    in.twist_in_tool_frame = frame == "tool";
  }
  const StationSnapshot s = snapshot();
  if (s.state != StationState::armed && s.state != StationState::moving && s.state != StationState::hold)
    throw CommandError("bad_state", fmt::format("{}: the station is {}; arm it first", type, to_string(s.state)));
  Mode mode;
  {
    std::lock_guard lock(inbox_mu_);
    mode = inbox_.mode;
  }
  const bool joint_input = in.kind == motion::InputKind::joint_target || in.kind == motion::InputKind::joint_jog;
  if (mode == Mode::trajectory) throw CommandError("bad_state", fmt::format("{}: the trajectory mode drives the arm; stop it or change the mode first", type));
  if (joint_input != (mode == Mode::direct))
    throw CommandError("bad_state", fmt::format("{} needs the {} mode (the station is in {})", type,
                                                joint_input ? "direct" : "inverse, restricted or constrained", to_string(mode)));
  in.refuse_out_of_reach = mode == Mode::inverse;
  post_input(in, epoch);
  return json::object();
}

json Station::scene_command(const std::string& type, const json& m) {
  JsonFields f(m, type, {"type", "id", "t_s"});
  std::lock_guard lock(scene_mu_);
  json reply = json::object();
  if (type == "scene_set") {
    Scene next = Scene::from_json(f.at("scene"), "scene_set: scene");
    f.finish();
    if (!grasped_id_.empty() && !next.find(grasped_id_)) {
      coupling_ = motion::GraspCoupling{};
      grasped_id_.clear();
    }
    scene_ = std::move(next);
  } else if (type == "scene_add") {
    SceneItem item = Scene::item_from_json(f.at("item"), "scene_add: item");
    f.finish();
    reply["item_id"] = scene_.add(std::move(item));
  } else if (type == "scene_update") {
    const std::string id = f.string("item_id");
    SceneItem item = Scene::item_from_json(f.at("item"), fmt::format("scene_update \"{}\": item", id));
    f.finish();
    if (id == grasped_id_) throw CommandError("bad_state", fmt::format("scene_update: \"{}\" is grasped; release it first", id));
    scene_.update(id, std::move(item));
  } else if (type == "scene_remove") {
    const std::string id = f.string("item_id");
    f.finish();
    scene_.remove(id);
    if (id == grasped_id_) {
      coupling_ = motion::GraspCoupling{};
      grasped_id_.clear();
    }
  } else if (type == "grasp") {
    const std::string want = f.string_or("item_id", "");
    f.finish();
    if (!grasped_id_.empty()) throw CommandError("bad_state", fmt::format("grasp: already holding \"{}\"", grasped_id_));
    const Eigen::Isometry3d T_tool = iso(snapshot().T_base_tool_commanded);
    SceneItem* best = nullptr;
    double best_d = INFINITY;
    for (const SceneItem& it : scene_.items()) {
      if (it.kind != SceneItemKind::object || (!want.empty() && it.id != want)) continue;
      const double d = (it.object.T_base_object.translation() - T_tool.translation()).norm();
      if (d < best_d) {
        best_d = d;
        best = scene_.find(it.id);
      }
    }
    if (!best) throw std::out_of_range(want.empty() ? "grasp: the scene has no objects" : fmt::format("grasp: no object with id \"{}\"", want));
    if (!coupling_.grasp(best->object, T_tool, options_.grasp_distance_mm))
      throw CommandError("bad_state", fmt::format("grasp: \"{}\" is {:.1f} mm from the tool; come within {:.0f} mm", best->id, best_d, options_.grasp_distance_mm));
    grasped_id_ = best->id;
    T_tool_grasped_ = T_tool.inverse() * best->object.T_base_object;
    reply["grasped"] = grasped_id_;
  } else if (type == "release") {
    f.finish();
    if (grasped_id_.empty()) throw CommandError("bad_state", "release: nothing is grasped");
    SceneItem* it = scene_.find(grasped_id_);
    if (it) coupling_.release(it->object, iso(snapshot().T_base_tool_commanded));
    reply["released"] = grasped_id_;
    grasped_id_.clear();
  }
  scene_changed();
  return reply;
}

json Station::trajectory_command(const std::string& type, const json& m, std::uint64_t epoch) {
  JsonFields f(m, type, {"type", "id", "t_s"});
  const size_t n = static_cast<size_t>(dof_);
  if (type == "pause" || type == "resume") {
    f.finish();
    std::lock_guard lock(inbox_mu_);
    if (epoch != estop_epoch_.load()) voided(type);
    inbox_.play = type == "pause" ? Inbox::PlayCommand::pause : Inbox::PlayCommand::resume;
    return json::object();
  }
  if (type == "waypoint_add" || type == "waypoints_set" || type == "waypoints_clear") {
    std::lock_guard lock(waypoints_mu_);
    if (type == "waypoints_clear") {
      f.finish();
      waypoints_.clear();
    } else if (type == "waypoint_add") {
      const std::string space = f.has("space") ? f.choice("space", {"joint", "task"}) : "joint";
      f.finish();
      const StationSnapshot s = snapshot();
      Waypoint w;
      w.joint = space == "joint";
      w.q_rad.assign(s.q_commanded_rad.begin(), s.q_commanded_rad.begin() + static_cast<std::ptrdiff_t>(n));
      w.T = iso(s.T_base_tool_commanded);
      waypoints_.push_back(std::move(w));
    } else {
      const json& list = f.at("waypoints");
      f.finish();
      if (!list.is_array() || list.empty() || list.size() > 1000) throw std::invalid_argument("waypoints_set: \"waypoints\": expected an array of 1..1000 waypoints");
      std::vector<Waypoint> next;
      for (size_t k = 0; k < list.size(); ++k) {
        JsonFields wf(list[k], fmt::format("waypoints_set: waypoints[{}]", k));
        Waypoint w;
        if (wf.has("deg")) {
          const std::vector<double> d = wf.numbers("deg", n);
          for (size_t i = 0; i < n; ++i) {
            check_joint_deg(wf.where(), i, d[i]);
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
      waypoints_ = std::move(next);
    }
    json list = json::array();
    for (const Waypoint& w : waypoints_) {
      json j = pose_json(w.T);
      if (w.joint) {
        json d = json::array();
        for (double q : w.q_rad) d.push_back(q / kDeg);
        j = {{"deg", d}};
      }
      list.push_back(j);
    }
    return {{"waypoints", list}};
  }

  // play: build the plan here (allocates), hand it to the control loop.
  const StationSnapshot s = snapshot();
  auto plan = std::make_shared<Plan>();
  const double speed = f.number_or("speed", 1, 0.05, 2);
  // "space" names the kind of waypoints to play (the UI's selector); it must match them.
  const std::string space = f.has("space") ? f.choice("space", {"joint", "task"}) : "";
  f.finish();
  {
    std::lock_guard lock(waypoints_mu_);
    if (waypoints_.empty()) throw CommandError("bad_state", "play: no waypoints (waypoint_add or waypoints_set first)");
    const bool task = !waypoints_.front().joint;
    for (const Waypoint& w : waypoints_)
      if (w.joint == task) throw CommandError("bad_state", "play: mixing joint and task waypoints; use one kind per trajectory");
    if (!space.empty() && (space == "task") != task)
      throw CommandError("bad_state", fmt::format("play: \"space\" is {}, but the waypoints are {} waypoints; add {} waypoints or play with \"space\":\"{}\"",
                                                  space, task ? "task" : "joint", space, task ? "task" : "joint"));
    plan->count = static_cast<int>(waypoints_.size());
    double t = 0;
    if (!task) {
      plan->kind = Plan::Kind::joint;
      Eigen::VectorXd from(dof_), vmax(dof_), amax(dof_);
      for (int i = 0; i < dof_; ++i) {
        from[i] = s.q_commanded_rad[static_cast<size_t>(i)];
        const double v = options_.limits.max_velocity_rad_s[static_cast<size_t>(i)];
        const double a = options_.limits.max_acceleration_rad_s2[static_cast<size_t>(i)];
        vmax[i] = 0.8 * (v > 0 ? v : (model_.actuated_joint(i).max_velocity > 0 ? model_.actuated_joint(i).max_velocity : 1.0));
        amax[i] = 0.8 * (a > 0 ? a : 4.0);
      }
      for (const Waypoint& w : waypoints_) {
        Eigen::VectorXd to(dof_);
        for (int i = 0; i < dof_; ++i) to[i] = w.q_rad[static_cast<size_t>(i)];
        plan->joint_moves.emplace_back(from, to, vmax, amax, motion::Profile::trapezoidal);
        plan->start_s.push_back(t);
        t += plan->joint_moves.back().duration();
        from = to;
      }
    } else {
      plan->kind = Plan::Kind::task;
      Eigen::Isometry3d from = iso(s.T_base_tool_commanded);
      const double v = options_.playback_speed_mm_s, w = options_.playback_angular_deg_s * kDeg;
      std::vector<Eigen::Quaterniond> orientations = {Eigen::Quaterniond(from.linear())};
      for (const Waypoint& wp : waypoints_) {
        plan->task_lines.emplace_back(from, wp.T, v, 2 * v, w, 2 * w);
        plan->start_s.push_back(t);
        t += plan->task_lines.back().duration();
        from = wp.T;
        orientations.emplace_back(wp.T.linear());
      }
      if (orientations.size() > 2) plan->orientation.emplace(std::move(orientations));
    }
    plan->duration_s = t;
  }
  start_plan(type, std::move(plan), speed, epoch);
  return json::object();
}

void Station::start_plan(const std::string& type, std::shared_ptr<Plan> plan, double speed, std::uint64_t epoch) {
  const StationState state = snapshot().state;
  if (state != StationState::armed && state != StationState::hold && state != StationState::moving)
    throw CommandError("bad_state", fmt::format("{}: the station is {}; arm it first", type, to_string(state)));
  std::lock_guard lock(inbox_mu_);
  if (epoch != estop_epoch_.load()) voided(type);
  inbox_.mode = Mode::trajectory;
  inbox_.has_input = false;
  inbox_.plan = std::move(plan);
  inbox_.play = Inbox::PlayCommand::start;
  inbox_.play_speed = speed;
}

json Station::storage_command(const std::string& type, const json& m, std::uint64_t epoch) {
  if (type == "sessions") {
    if (options_.recording_db.empty()) return {{"sessions", json::array()}};
    {
      std::lock_guard lock(recorder_mu_);
      if (recorder_) recorder_->flush();
    }
    RecordingStore store(options_.recording_db);
    json list = json::array();
    for (const SessionInfo& i : store.sessions())
      list.push_back({{"id", i.id}, {"started_utc", i.started_utc}, {"samples", i.samples}, {"events", i.events}, {"duration_s", i.duration_s}, {"note", i.note}, {"model", i.model}, {"robot", i.robot}});
    return {{"sessions", list}};
  }
  if (type == "calibration_save") {
    if (options_.calibration_path.empty())
      throw CommandError("bad_state", "calibration_save: this station has no calibration file to write (start it with --calibration-out FILE)");
    Calibration pending;
    {
      std::lock_guard lock(calib_mu_);
      pending = calib_proc_.calibration();
    }
    try {
      save_calibration(pending, options_.calibration_path);
    } catch (const std::runtime_error& e) {
      throw CommandError("device", fmt::format("calibration_save: {}", e.what()));
    }
    return {{"path", options_.calibration_path},
            {"note", fmt::format("saved; the running station keeps its calibration until it is started again with --calibration {}", options_.calibration_path)}};
  }
  // replay: load the session here (SQLite), then hand the plan to the loop.
  const size_t n = static_cast<size_t>(dof_);
  JsonFields f(m, type, {"type", "id", "t_s"});
  const std::int64_t session = f.integer_in("session", 1, INT64_MAX);
  const double speed = f.number_or("speed", 1, 0.05, 2);
  f.finish();
  if (options_.recording_db.empty()) throw CommandError("bad_state", "replay: this station has no recording database (--db FILE)");
  {
    std::lock_guard lock(recorder_mu_);
    if (recorder_) recorder_->flush();
  }
  RecordingStore store(options_.recording_db);
  const std::vector<RecordedSample> samples = store.samples(session);  // throws std::invalid_argument naming the known ids
  if (samples.size() < 2) throw CommandError("bad_state", fmt::format("replay: session {} has {} samples", session, samples.size()));
  if (samples.front().dof != dof_) throw CommandError("bad_state", fmt::format("replay: session {} has {} joints, the model {}", session, samples.front().dof, dof_));
  auto plan = std::make_shared<Plan>();
  plan->kind = Plan::Kind::recorded;
  // Start from where the arm is: the first sample is reached by a joint move first.
  const double t_first = samples.front().t_s;
  for (const RecordedSample& r : samples) {
    plan->sample_t.push_back(r.t_s - t_first);
    std::array<double, kMaxDof> q{};
    for (size_t i = 0; i < n; ++i) q[i] = std::clamp(r.q_commanded_rad[i], servo_->lower(static_cast<int>(i)), servo_->upper(static_cast<int>(i)));
    plan->sample_q.push_back(q);
  }
  plan->duration_s = plan->sample_t.back();
  plan->count = static_cast<int>(samples.size());
  start_plan(type, std::move(plan), speed, epoch);
  return json::object();
}

json Station::recording_command(const std::string& type, const json& m) {
  JsonFields f(m, type, {"type", "id", "t_s"});
  const std::string action = f.choice("action", {"start", "stop"});
  const std::string note = f.string_or("note", "");
  f.finish();
  std::lock_guard lock(recorder_mu_);
  if (!recorder_) throw CommandError("bad_state", "record: this station has no recording database (--db FILE)");
  if (action == "start") {
    if (recording_) throw CommandError("bad_state", fmt::format("record: already recording session {}", recording_session_.load()));
    recording_t0_ = now_s();
    transitions_recorded_ = snapshot().transition_count;  // earlier changes are not this session's
    recording_session_ = recorder_->begin_session(model_.name(), options_.robot.empty() ? backend_->describe() : options_.robot, note);
    recording_ = true;
    return {{"session", recording_session_.load()}};
  }
  if (!recording_) throw CommandError("bad_state", "record: not recording");
  record_transitions_locked(snapshot());  // the changes up to now belong to this session
  recording_ = false;
  recorder_->flush();
  return {{"session", recording_session_.load()}};
}
}  // namespace telearm::station
