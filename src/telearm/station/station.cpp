#include "telearm/station/station.hpp"

#include "telearm/api/messages.hpp"
#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/kinematics/rotation.hpp"
#include "telearm/station/json_fields.hpp"
#include "telearm/station/recorder.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <future>
#include <stdexcept>

namespace telearm::station {

using nlohmann::json;
using Clock = std::chrono::steady_clock;
constexpr double kDeg = M_PI / 180;

const char* to_string(StationState s) noexcept {
  switch (s) {
    case StationState::connecting: return "CONNECTING";
    case StationState::idle: return "IDLE";
    case StationState::armed: return "ARMED";
    case StationState::moving: return "MOVING";
    case StationState::hold: return "HOLD";
    case StationState::estop: return "ESTOP";
    case StationState::link_lost: return "LINK_LOST";
  }
  return "?";
}

const char* to_string(Mode m) noexcept {
  switch (m) {
    case Mode::direct: return "direct";
    case Mode::inverse: return "inverse";
    case Mode::restricted: return "restricted";
    case Mode::constrained: return "constrained";
    case Mode::trajectory: return "trajectory";
  }
  return "?";
}

const char* to_string(PlaybackState s) noexcept {
  switch (s) {
    case PlaybackState::idle: return "idle";
    case PlaybackState::playing: return "playing";
    case PlaybackState::paused: return "paused";
  }
  return "?";
}

namespace {

// A refused command: `code` is the API's error code (docs/api.md).
struct CommandError : std::runtime_error {
  CommandError(std::string c, const std::string& what) : std::runtime_error(what), code(std::move(c)) {}
  std::string code;
};

// Jobs waiting for the device or storage thread before new ones are refused as busy.
constexpr std::size_t kMaxQueuedJobs = 32;

[[noreturn]] void voided(const std::string& type) {
  throw CommandError("voided", fmt::format("{}: voided by an e-stop that arrived after it (nothing was done)", type));
}

// Runs `f` and turns its outcome into the reply object (never throws for bad input).
template <class F>
json reply_from(const json& id, F&& f) {
  json r;
  try {
    r = f();
    r["ok"] = true;
  } catch (const CommandError& e) {
    r = {{"ok", false}, {"code", e.code}, {"error", e.what()}};
  } catch (const std::out_of_range& e) {
    r = {{"ok", false}, {"code", "not_found"}, {"error", e.what()}};
  } catch (const std::exception& e) {
    r = {{"ok", false}, {"code", "bad_message"}, {"error", e.what()}};
  }
  r["type"] = "reply";
  if (!id.is_null()) r["id"] = id;
  return r;
}

const std::vector<std::string> kModes = {"direct", "inverse", "restricted", "constrained", "trajectory"};

Mode mode_from(const std::string& s) {
  for (size_t i = 0; i < kModes.size(); ++i)
    if (kModes[i] == s) return static_cast<Mode>(i);
  return Mode::direct;
}

json vec3(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }

Eigen::Isometry3d iso(const Pose3x4& p) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T.linear()(r, c) = p.m[static_cast<size_t>(4 * r + c)];
    T.translation()[r] = p.m[static_cast<size_t>(4 * r + 3)];
  }
  return T;
}

json zyx_deg(const Eigen::Matrix3d& R) {
  const ZyxAngles a = zyx_from_rotation(R);
  return json::array({a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg});
}

json pose_json(const Eigen::Isometry3d& T) { return {{"position_mm", vec3(T.translation())}, {"zyx_deg", zyx_deg(T.linear())}}; }

double percentile(std::array<double, 512> values, std::size_t n, double p) {
  if (n == 0) return 0;
  n = std::min(n, values.size());
  const auto k = static_cast<std::ptrdiff_t>(std::min<double>(static_cast<double>(n) - 1, std::floor(p * static_cast<double>(n))));
  std::nth_element(values.begin(), values.begin() + k, values.begin() + static_cast<std::ptrdiff_t>(n));
  return values[static_cast<size_t>(k)];
}

// The URL a mesh file is served at (`telearm run` serves the URDF's directory under /meshes/):
// package://NAME/rest -> /meshes/rest (the URDF's directory stands in for every package root),
// a relative path -> /meshes/path; absolute paths, file:// and other schemes, and paths with
// ".." have no URL (null): they are outside what is served.
json mesh_url(const std::string& path) {
  std::string rel = path;
  if (rel.rfind("package://", 0) == 0) {
    const size_t slash = rel.find('/', 10);
    if (slash == std::string::npos) return nullptr;
    rel = rel.substr(slash + 1);
  } else if (rel.find("://") != std::string::npos) {
    return nullptr;
  }
  if (rel.empty() || rel.front() == '/' || rel.find("..") != std::string::npos) return nullptr;
  return "/meshes/" + rel;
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
json visuals_json(const RobotModel& model, int state_frames) {
  json out = json::array();
  for (const LinkGeometry& g : model.link_geometry()) {
    if (g.frame < 0 || g.frame + 1 >= state_frames) continue;  // the last state frame is the tool
    for (const Shape& sh : g.visuals) {
      json v = {{"frame", g.frame}, {"link", g.link_name}, {"T_frame_shape", row_major_3x4(g.T_frame_link * sh.T_link_shape)},
                {"kind", shape_kind_name(sh.kind)}, {"material", sh.material}};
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

// The device, link and control counters of a snapshot: part of every state, and what the
// recorder keeps once a second as link statistics.
json health_json(const StationSnapshot& s) {
  const BackendStatus& b = s.backend;
  json pulses = json::array(), commanded = json::array();
  for (size_t c = 0; c < b.current_us.size(); ++c) {
    pulses.push_back(b.current_us[c]);
    commanded.push_back(b.commanded_us[c]);
  }
  const double age = std::isfinite(b.telemetry_age_s) ? b.telemetry_age_s : -1;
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
        {"targets_refused", b.targets_refused}}},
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
        {"pulses_refused", s.pulses_refused}}}
  };
}

}  // namespace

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
};

namespace {
// The model the station runs: the given chain with its limits narrowed to what the servos can
// reach through the calibration, so IK branches, limits and the UI's sliders agree with the arm.
RobotModel reachable_model(const RobotModel& model, const Calibration& calibration) {
  calibration.validate(model);
  Eigen::VectorXd lo(model.dof()), hi(model.dof());
  for (int i = 0; i < model.dof(); ++i) calibration.joint_range_rad(i, lo[i], hi[i]);
  return model.with_narrowed_limits(lo, hi);
}
}  // namespace

Station::Station(RobotModel model, Calibration calibration, std::unique_ptr<RobotBackend> backend, StationOptions options, Scene scene)
    : model_(reachable_model(model, calibration)),
      calibration_(std::move(calibration)),
      backend_(std::move(backend)),
      options_(std::move(options)),
      dof_(model_.dof()),
      t0_(Clock::now()),
      fk_measured_(model_),
      scene_(std::move(scene)) {
  if (!backend_) throw std::invalid_argument("station: no robot backend");
  calib_proc_ = CalibrationProcedure(calibration_);
  if (!(options_.rate_hz >= 1 && options_.rate_hz <= 1000))
    throw std::invalid_argument(fmt::format("station: control rate must be 1..1000 Hz, got {}", options_.rate_hz));
  if (dof_ > kMaxDof) throw std::invalid_argument(fmt::format("station: at most {} joints, model '{}' has {}", kMaxDof, model_.name(), dof_));
  // Start at home, kept off the limits by the margin; the loop then follows the measured arm.
  Eigen::VectorXd q0 = model_.home();
  const double margin = options_.limits.joint_margin_rad;
  for (int i = 0; i < dof_; ++i) {
    const Joint& j = model_.actuated_joint(i);
    q0[i] = std::clamp(q0[i], j.min + margin, std::max(j.min + margin, j.max - margin));
  }
  servo_ = std::make_unique<motion::TeleopServo>(model_, options_.limits, q0);  // closed-form or numeric IK (see TeleopServo)
  servo_->set_fixtures(scene_.fixtures(false));
  plan_q_ = plan_qd_ = plan_qdd_ = Eigen::VectorXd::Zero(dof_);
  work_.dof = dof_;
  snap_ = work_;
  if (!options_.recording_db.empty()) recorder_ = std::make_unique<Recorder>(options_.recording_db);
  device_jobs_ = std::make_unique<JobThread>(kMaxQueuedJobs);
  storage_jobs_ = std::make_unique<JobThread>(kMaxQueuedJobs);
  estop_thread_ = std::thread([this] { estop_loop(); });
}

Station::~Station() {
  stop();
  {
    std::lock_guard lock(estop_req_mu_);
    estop_thread_stop_ = true;  // an e-stop still requested is sent first
  }
  estop_cv_.notify_all();
  if (estop_thread_.joinable()) estop_thread_.join();
}

double Station::now_s() const { return std::chrono::duration<double>(Clock::now() - t0_).count(); }

void Station::start(std::chrono::milliseconds connect_timeout) {
  if (running_.exchange(true)) return;
  try {
    backend_->connect(connect_timeout);
  } catch (...) {
    running_ = false;
    throw;
  }
  control_ = std::thread([this] { control_loop(); });
  housekeeping_ = std::thread([this] { housekeeping_loop(); });
  // Return once the loop has seen the connected device, so a first `arm` is not refused.
  wait_for([](const StationSnapshot& x) { return x.state != StationState::connecting; }, std::chrono::milliseconds(2000));
}

void Station::stop() {
  // Device and storage work first: an `arm` still waiting must not complete after the disarm
  // below (queued jobs are answered "station stopping").
  device_jobs_->stop();
  storage_jobs_->stop();
  if (!running_.exchange(false)) return;
  if (control_.joinable()) control_.join();
  snap_cv_.notify_all();
  if (housekeeping_.joinable()) housekeeping_.join();
  if (backend_->status().device == DeviceStatus::armed) backend_->disarm();
  std::lock_guard lock(recorder_mu_);
  if (recorder_) recorder_->flush();
}

// While recording: every station state change (from the loop's transition ring, so none is
// missed between two looks) and the link statistics once a second — strings and JSON, so here
// and not in the control loop.
void Station::record_transitions_locked(const StationSnapshot& s) {
  const std::uint64_t first = std::max(transitions_recorded_, s.transition_count > s.transitions.size() ? s.transition_count - s.transitions.size() : 0);
  for (std::uint64_t k = first; k < s.transition_count; ++k) {
    const StationSnapshot::Transition& tr = s.transitions[k % s.transitions.size()];
    if (recorder_ && recording_)
      recorder_->record_event(tr.t_s - recording_t0_.load(), "state", fmt::format("{} -> {}", to_string(tr.from), to_string(tr.to)));
  }
  transitions_recorded_ = s.transition_count;
}

void Station::housekeeping_loop() {
  auto next_stats = Clock::now();
  while (running_.load()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    const StationSnapshot s = snapshot();
    std::lock_guard lock(recorder_mu_);
    record_transitions_locked(s);
    if (!recorder_ || !recording_) continue;
    if (Clock::now() >= next_stats) {
      next_stats = Clock::now() + std::chrono::seconds(1);
      recorder_->record_link_stats(now_s() - recording_t0_.load(), health_json(s).dump());
    }
  }
}

void Station::control_loop() {
  const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / options_.rate_hz));
  auto deadline = Clock::now();
  double last = now_s();
  while (running_.load(std::memory_order_relaxed)) {
    const auto woke = Clock::now();
    const double jitter_us = std::chrono::duration<double, std::micro>(woke - deadline).count();
    const double now = now_s();
    tick(now, std::max(1e-4, now - last));
    last = now;
    const auto done = Clock::now();
    const double cycle_us = std::chrono::duration<double, std::micro>(done - woke).count();
    cycle_us_[cycle_n_ % cycle_us_.size()] = cycle_us;
    jitter_us_[cycle_n_ % jitter_us_.size()] = jitter_us;
    ++cycle_n_;
    work_.cycle_max_us = std::max(work_.cycle_max_us, cycle_us);
    if (cycle_n_ % 100 == 0) {
      if (cycle_n_ > 100) work_.rate_hz = 100 / std::chrono::duration<double>(woke - rate_window_start_).count();
      rate_window_start_ = woke;
      work_.cycle_p99_us = percentile(cycle_us_, cycle_n_, 0.99);
      work_.jitter_p99_us = percentile(jitter_us_, cycle_n_, 0.99);
    }
    deadline += period;
    if (done > deadline) {  // overran: count it and restart the grid instead of bursting
      ++work_.overruns;
      deadline = done + period;
    }
    std::this_thread::sleep_until(deadline);
  }
}

void Station::tick(double now, double dt) {
  const BackendStatus st = backend_->status();
  const size_t n = static_cast<size_t>(dof_);

  // 1. The latest intent (never wait for a command thread: a contended tick reuses the last).
  bool new_fixtures = false;
  Inbox::PlayCommand play = Inbox::PlayCommand::none;
  {
    std::unique_lock lock(inbox_mu_, std::try_to_lock);
    if (lock.owns_lock()) {
      active_.mode = inbox_.mode;
      active_.gripper_open = inbox_.gripper_open;
      if (inbox_.has_input) {
        active_.input = inbox_.input;
        active_.has_input = true;
        inbox_.has_input = false;
      }
      if (inbox_.fixtures_dirty) {
        active_.fixtures.swap(inbox_.fixtures);
        inbox_.fixtures_dirty = false;
        new_fixtures = true;
      }
      if (inbox_.play != Inbox::PlayCommand::none) {
        play = inbox_.play;
        inbox_.play = Inbox::PlayCommand::none;
        if (play == Inbox::PlayCommand::start) plan_.swap(inbox_.plan);
        playback_speed_ = inbox_.play_speed;
      }
      active_.stop_generation = inbox_.stop_generation;
    }
  }
  if (new_fixtures) servo_->set_fixtures(std::move(active_.fixtures));  // allocates: only on a scene edit

  // 2. The measured arm, through the calibration (joints without a servo mirror the command).
  const bool connected = st.device != DeviceStatus::disconnected && st.device != DeviceStatus::incompatible;
  const bool meas_valid = connected && st.telemetry_age_s < 0.5;
  std::array<double, kMaxDof> q_before{};  // this cycle's starting command
  for (size_t i = 0; i < n; ++i) q_before[i] = servo_->q_commanded()[i];
  for (size_t i = 0; i < n; ++i) {
    const int ch = calibration_.joints[i].servo_channel;
    const double us = ch >= 0 ? st.current_us[static_cast<size_t>(ch)] : 0;
    work_.q_measured_rad[i] = (meas_valid && ch >= 0 && us > 0)
                                  ? calibration_.joint_rad(static_cast<int>(i), calibration_.servo_deg_from_pulse(us))
                                  : q_before[i];
  }
  work_.measured_valid = meas_valid;

  // 3. Motion: only while armed; otherwise follow the measured arm so arming never jumps.
  const bool armed = st.device == DeviceStatus::armed && !estop_latched_.load();
  motion::StepResult step;
  bool moved = false;  // the command changed this cycle (braking and stale stopping included)
  if (!armed) {
    if (meas_valid) servo_->reset(std::span<const double>(work_.q_measured_rad.data(), n));
    active_.has_input = false;
    playback_ = PlaybackState::idle;
    had_motion_since_arm_ = false;
    seen_stop_generation_ = active_.stop_generation;
  } else {
    motion::OperatorInput in;
    if (active_.stop_generation != seen_stop_generation_) {
      seen_stop_generation_ = active_.stop_generation;
      playback_ = PlaybackState::idle;
      active_.has_input = false;
      in.kind = motion::InputKind::joint_jog;  // zero velocity: decelerate and hold
      in.t_s = now;
    }
    if (active_.has_input) {
      in = active_.input;
      active_.has_input = false;
    }
    switch (play) {
      case Inbox::PlayCommand::start:
        if (plan_) {
          playback_ = PlaybackState::playing;
          playback_t_ = 0;
        }
        break;
      case Inbox::PlayCommand::pause:
        if (playback_ == PlaybackState::playing) playback_ = PlaybackState::paused;
        break;
      case Inbox::PlayCommand::resume:
        if (playback_ == PlaybackState::paused) playback_ = PlaybackState::playing;
        break;
      case Inbox::PlayCommand::stop:
        playback_ = PlaybackState::idle;
        break;
      case Inbox::PlayCommand::none: break;
    }
    if (playback_ != PlaybackState::idle && plan_) {
      const Plan& p = *plan_;
      if (playback_ == PlaybackState::playing) playback_t_ = std::min(p.duration_s, playback_t_ + dt * playback_speed_);
      in = motion::OperatorInput{};
      in.t_s = now;
      if (p.kind == Plan::Kind::recorded) {
        const auto it = std::upper_bound(p.sample_t.begin(), p.sample_t.end(), playback_t_);
        const size_t k = static_cast<size_t>(std::max<std::ptrdiff_t>(1, it - p.sample_t.begin()));
        const size_t hi = std::min(k, p.sample_t.size() - 1), lo = hi - 1;
        const double span = p.sample_t[hi] - p.sample_t[lo];
        const double f = span > 0 ? std::clamp((playback_t_ - p.sample_t[lo]) / span, 0.0, 1.0) : 1.0;
        in.kind = motion::InputKind::joint_target;
        for (size_t i = 0; i < n; ++i) in.joints[i] = p.sample_q[lo][i] + f * (p.sample_q[hi][i] - p.sample_q[lo][i]);
        work_.playback_index = static_cast<int>(hi);
      } else {
        const auto it = std::upper_bound(p.start_s.begin(), p.start_s.end(), playback_t_);
        const size_t seg = static_cast<size_t>(std::max<std::ptrdiff_t>(1, it - p.start_s.begin()) - 1);
        const double ts = playback_t_ - p.start_s[seg];
        if (p.kind == Plan::Kind::joint) {
          p.joint_moves[seg].sample(ts, plan_q_, plan_qd_, plan_qdd_);
          in.kind = motion::InputKind::joint_target;
          for (size_t i = 0; i < n; ++i) in.joints[i] = plan_q_[static_cast<Eigen::Index>(i)];
        } else {
          in.kind = motion::InputKind::tool_pose;
          in.T_base_tool = p.task_lines[seg].sample(ts);
          // Positions on straight lines; the orientation on one SQUAD curve through all the
          // waypoints, so it does not kink at each one (SLERP per line would).
          if (p.orientation)
            in.T_base_tool.linear() = p.orientation->sample(static_cast<double>(seg) + p.task_lines[seg].progress(ts)).toRotationMatrix();
        }
        work_.playback_index = static_cast<int>(seg) + 1;
      }
      if (playback_ == PlaybackState::paused) {  // hold where the player stopped
        in.kind = motion::InputKind::joint_jog;
        in.joints.fill(0);
      }
    }
    step = servo_->step(in, dt, now);
    if (playback_ == PlaybackState::playing && plan_ && playback_t_ >= plan_->duration_s &&
        (step.status == motion::StepStatus::holding || step.status == motion::StepStatus::limit_reached ||
         step.status == motion::StepStatus::unreachable))
      playback_ = PlaybackState::idle;
    for (size_t i = 0; i < n; ++i) moved = moved || servo_->q_commanded()[i] != q_before[i];
    if (moved || playback_ == PlaybackState::playing) had_motion_since_arm_ = true;
  }

  // 4. Pulses to the device (latest-value; the backend never blocks the loop).
  const auto q_cmd = servo_->q_commanded();
  const double grip_deg = options_.gripper_closed_servo_deg +
                          active_.gripper_open * (options_.gripper_open_servo_deg - options_.gripper_closed_servo_deg);
  if (armed) {
    std::array<double, kBackendChannels> pulses{};
    for (size_t c = 0; c < pulses.size(); ++c) pulses[c] = st.commanded_us[c] > 0 ? st.commanded_us[c] : 1500;
    if (calibration_.pulses_from_joints(q_cmd, pulses, calibration_.pulse_us(grip_deg)))
      backend_->send_pulses(pulses);
    else
      ++work_.pulses_refused;
  }

  // 5. State.
  if (connected) ever_connected_ = true;
  StationState s;
  if (estop_latched_.load() || st.device == DeviceStatus::estop) s = StationState::estop;
  else if (st.device == DeviceStatus::disconnected) s = ever_connected_ ? StationState::link_lost : StationState::connecting;
  else if (st.device == DeviceStatus::link_lost || st.device == DeviceStatus::incompatible) s = StationState::link_lost;
  else if (st.device == DeviceStatus::disarmed) s = StationState::idle;
  else {
    const bool moving = playback_ == PlaybackState::playing || moved;
    s = moving ? StationState::moving : had_motion_since_arm_ ? StationState::hold : StationState::armed;
  }

  // 6. Publish.
  if (s != work_.state && work_.seq > 0) {
    work_.transitions[work_.transition_count % work_.transitions.size()] = {now, work_.state, s};
    ++work_.transition_count;
  }
  const FkWorkspace& fk_cmd = servo_->frames();
  forward_kinematics(model_, std::span<const double>(work_.q_measured_rad.data(), n), fk_measured_);
  work_.seq += 1;
  work_.ticks += 1;
  work_.t_s = now;
  work_.state = s;
  work_.mode = active_.mode;
  work_.step = step.status;
  work_.reachability = step.reachability;
  work_.residual_mm = step.position_residual_mm;
  work_.residual_rad = step.orientation_residual_rad;
  work_.speed_scale = step.speed_scale;
  work_.manipulability = step.manipulability;
  for (size_t i = 0; i < n; ++i) work_.q_commanded_rad[i] = q_cmd[i];
  work_.gripper_open = active_.gripper_open;
  const size_t frames = std::min(fk_cmd.T_base_link.size() + 1, work_.frames_commanded.size());
  work_.frame_count = static_cast<int>(frames);
  for (size_t f = 0; f + 1 < frames; ++f) {
    work_.frames_commanded[f] = Pose3x4::from(fk_cmd.T_base_link[f]);
    work_.frames_measured[f] = Pose3x4::from(fk_measured_.T_base_link[f]);
  }
  work_.frames_commanded[frames - 1] = work_.T_base_tool_commanded = Pose3x4::from(fk_cmd.T_base_tool);
  work_.frames_measured[frames - 1] = work_.T_base_tool_measured = Pose3x4::from(fk_measured_.T_base_tool);
  work_.backend = st;
  work_.playback = playback_;
  work_.playback_t_s = playback_t_;
  work_.playback_speed = playback_speed_;
  work_.playback_duration_s = plan_ ? plan_->duration_s : 0;
  work_.playback_count = plan_ ? plan_->count : 0;
  work_.recording = recording_.load();
  work_.recording_session = recording_session_.load();
  {
    std::lock_guard lock(snap_mu_);
    snap_ = work_;
  }
  snap_cv_.notify_all();

  // 7. Recorder (a bounded queue; a full queue drops and counts, never blocks).
  if (work_.recording) {
    std::unique_lock lock(recorder_mu_, std::try_to_lock);
    if (lock.owns_lock() && recorder_) {
      RecordedSample r;
      r.t_s = now - recording_t0_.load();
      r.mode = static_cast<int>(active_.mode);
      r.dof = dof_;
      for (size_t i = 0; i < n; ++i) {
        r.q_commanded_rad[i] = work_.q_commanded_rad[i];
        r.q_measured_rad[i] = work_.q_measured_rad[i];
      }
      const Eigen::Quaterniond q(fk_cmd.T_base_tool.linear());
      const Eigen::Vector3d p = fk_cmd.T_base_tool.translation();
      r.tool_pose = {p.x(), p.y(), p.z(), q.w(), q.x(), q.y(), q.z()};
      recorder_->record(r);
    }
  }
}

StationSnapshot Station::snapshot() const {
  std::lock_guard lock(snap_mu_);
  return snap_;
}

bool Station::wait_for(const std::function<bool(const StationSnapshot&)>& pred, std::chrono::milliseconds timeout) const {
  const auto until = Clock::now() + timeout;
  std::unique_lock lock(snap_mu_);
  const std::uint64_t after = snap_.seq;
  return snap_cv_.wait_until(lock, until, [&] { return snap_.seq > after && pred(snap_); });
}

std::uint64_t Station::state_seq() {
  std::lock_guard lock(snap_mu_);
  return snap_.seq;
}

json Station::state() {
  json j = state_to_json(snapshot(), model_);
  std::lock_guard lock(scene_mu_);
  j["grasped"] = grasped_id_.empty() ? json(nullptr) : json(grasped_id_);
  return j;
}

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
  (void)model;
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
        {"duration_s", s.playback_duration_s}}},
  };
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
                      {"home_deg", home[i] / kDeg},
                      {"frame", model_.joint_index(i)}});
  const int frames = snapshot().frame_count;
  json links = json::array();
  for (int f = 0; f + 1 < frames; ++f) links.push_back({{"from", f}, {"to", f + 1}, {"radius_mm", options_.limits.link_radius_mm}});
  json w = {{"type", "welcome"},
            {"api", 1},
            {"model", {{"name", model_.name()}, {"dof", dof_}, {"joints", joints}, {"gripper", calibration_.gripper_channel >= 0}, {"links", links},
                       {"visuals", visuals_json(model_, frames)}}},
            {"scene", scene()},
            {"robot", options_.robot.empty() ? backend_->describe() : options_.robot},
            {"backend", backend_->describe()},
            {"firmware", backend_->firmware()},
            {"telemetry_hz", options_.telemetry_hz},
            {"rate_hz", options_.rate_hz},
            {"modes", kModes},
            {"recording_available", recorder_ != nullptr}};
  {
    std::lock_guard lock(scene_mu_);
    w["grasped"] = grasped_id_.empty() ? json(nullptr) : json(grasped_id_);
  }
  return w;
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

void Station::scene_changed() {
  std::vector<motion::Fixture> f;
  {
    std::lock_guard lock(inbox_mu_);
    f = scene_.fixtures(inbox_.mode == Mode::constrained);
    inbox_.fixtures = std::move(f);
    inbox_.fixtures_dirty = true;
  }
  scene_version_.fetch_add(1);
}

void Station::post_input(const motion::OperatorInput& in, std::uint64_t epoch) {
  std::lock_guard lock(inbox_mu_);
  // Under inbox_mu_: an e-stop bumps the epoch before its post_stop takes this lock, so an input
  // posted after that stop sees the new epoch, and one posted before is cleared by it.
  if (epoch != estop_epoch_.load()) voided("motion input");
  inbox_.input = in;
  inbox_.has_input = true;
}

void Station::post_stop() {
  std::lock_guard lock(inbox_mu_);
  inbox_.has_input = false;
  inbox_.play = Inbox::PlayCommand::stop;
  inbox_.stop_generation += 1;
}

void Station::on_lease_lost() { post_stop(); }

json Station::handle(const json& message) {
  std::promise<json> reply;
  std::future<json> f = reply.get_future();
  handle_async(message, estop_epoch_.load(), [&reply](json r) { reply.set_value(std::move(r)); });
  return f.get();  // every path calls done exactly once (JobThread answers cancelled jobs too)
}

std::uint64_t Station::estop_now(EstopConfirmed confirmed) {
  std::uint64_t epoch = 0;
  {
    std::lock_guard lock(estop_mu_);
    estop_latched_ = true;  // the control loop sends nothing more from its next tick
    epoch = ++estop_epoch_;  // everything received before now is void
  }
  post_stop();
  {
    std::lock_guard lock(estop_req_mu_);
    estop_requested_ = true;
    if (confirmed) estop_confirmations_.push_back(std::move(confirmed));
  }
  estop_cv_.notify_one();
  return epoch;
}

void Station::estop_loop() {
  std::unique_lock lock(estop_req_mu_);
  for (;;) {
    estop_cv_.wait(lock, [&] { return estop_requested_ || estop_thread_stop_; });
    if (!estop_requested_) return;
    estop_requested_ = false;
    std::vector<EstopConfirmed> confirmations;
    confirmations.swap(estop_confirmations_);
    lock.unlock();
    // Straight to the backend: no device_mu_ (an arm or reset waiting for the device holds it),
    // and the backend writes ESTOP ahead of anything queued.
    const BackendResult r = backend_->estop();
    (r.ok ? estops_confirmed_ : estops_unconfirmed_).fetch_add(1);
    const std::string why = r.ok ? std::string() : "e-stop is latched in the station, but the device did not confirm it: " + r.message;
    for (const EstopConfirmed& c : confirmations) c(r.ok, why);
    {
      std::lock_guard rec(recorder_mu_);
      if (recorder_ && recording_) recorder_->record_event(now_s() - recording_t0_.load(), "estop", r.ok ? "confirmed" : r.message);
    }
    lock.lock();
  }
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
