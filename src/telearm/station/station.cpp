// station.cpp — the Station's lifecycle, its control loop (one tick: status -> intent -> motion
// -> pulses -> snapshot -> recorder), the inbox the command threads post to, and the e-stop
// thread. Messages are handled in station_commands.cpp, state and welcome encoded in
// station_json.cpp.
#include "telearm/station/station.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/planning/collision_model.hpp"
#include "telearm/station/recorder.hpp"
#include "telearm/station/station_internal.hpp"
#include "telearm/station/station_planning.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace telearm::station {

using nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace detail;

// The state and mode names are the API's (the registry's choices, src/telearm/api): one list.
static_assert(static_cast<int>(StationState::connecting) == static_cast<int>(api::StateName::connecting) &&
              static_cast<int>(StationState::idle) == static_cast<int>(api::StateName::idle) &&
              static_cast<int>(StationState::armed) == static_cast<int>(api::StateName::armed) &&
              static_cast<int>(StationState::moving) == static_cast<int>(api::StateName::moving) &&
              static_cast<int>(StationState::hold) == static_cast<int>(api::StateName::hold) &&
              static_cast<int>(StationState::estop) == static_cast<int>(api::StateName::estop) &&
              static_cast<int>(StationState::link_lost) == static_cast<int>(api::StateName::link_lost));
const char* to_string(StationState s) noexcept { return api::to_string(static_cast<api::StateName>(s)); }

const char* to_string(Mode m) noexcept { return api::to_string(detail::api_mode(m)); }

const char* to_string(PlaybackState s) noexcept {
  switch (s) {
    case PlaybackState::idle: return "idle";
    case PlaybackState::playing: return "playing";
    case PlaybackState::paused: return "paused";
  }
  return "?";
}

namespace {

double percentile(std::array<double, 512> values, std::size_t n, double p) {
  if (n == 0) return 0;
  n = std::min(n, values.size());
  const auto k = static_cast<std::ptrdiff_t>(std::min<double>(static_cast<double>(n) - 1, std::floor(p * static_cast<double>(n))));
  std::nth_element(values.begin(), values.begin() + k, values.begin() + static_cast<std::ptrdiff_t>(n));
  return values[static_cast<size_t>(k)];
}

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
  if (options_.collision) {
    // The arm's collision geometry (URDF shapes and meshes, or the engine's capsules) and its
    // allowed-collision matrix, once; a mesh that cannot be read stops the station here.
    planning::CollisionModelOptions co;
    co.mesh_dir = options_.mesh_dir;
    co.link_radius_mm = options_.limits.link_radius_mm;
    collision_model_ = planning::CollisionModel::build(model_, co);
    checker_ = std::make_shared<const planning::CollisionChecker>(collision_model_, scene_obstacles(scene_));
    guard_ = std::make_unique<CollisionGuard>(checker_);
    servo_->set_guard(guard_.get());
  }
  plan_q_ = plan_qd_ = plan_qdd_ = Eigen::VectorXd::Zero(dof_);
  work_.dof = dof_;
  snap_.store(work_);
  if (!options_.recording_db.empty()) recorder_ = std::make_unique<Recorder>(options_.recording_db);
  device_jobs_ = std::make_unique<JobThread>(kMaxQueuedJobs);
  storage_jobs_ = std::make_unique<JobThread>(kMaxQueuedJobs);
  planner_jobs_ = std::make_unique<JobThread>(kMaxQueuedJobs);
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

double Station::now_s() const {
  if (options_.clock_s) return options_.clock_s();
  return std::chrono::duration<double>(Clock::now() - t0_).count();
}

void Station::start(std::chrono::milliseconds connect_timeout) {
  if (running_.exchange(true)) return;
  try {
    backend_->connect(connect_timeout);
  } catch (...) {
    running_ = false;
    throw;
  }
  try {
    inputs_.start();  // the leader arm and the IMU, when given: a device that cannot start stops the start
  } catch (...) {
    running_ = false;
    throw;
  }
  if (options_.manual_loop) return;  // the caller steps the loop (step())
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
  planner_jobs_->stop();
  if (!running_.exchange(false)) return;
  if (control_.joinable()) control_.join();
  inputs_.stop();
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

void Station::step() {
  if (!options_.manual_loop) throw std::logic_error("Station::step() needs StationOptions::manual_loop (a control thread is running)");
  const double now = now_s();
  tick(now, last_step_s_ < 0 ? 1.0 / options_.rate_hz : std::max(1e-4, now - last_step_s_));
  last_step_s_ = now;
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
      active_.gripper_open = inbox_gripper_ = inbox_.gripper_open;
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
      if (inbox_.checker_dirty) {
        active_.checker.swap(inbox_.checker);
        inbox_.checker_dirty = false;
        active_.checker_dirty = true;
      }
      if (inbox_.play != Inbox::PlayCommand::none) {
        play = inbox_.play;
        inbox_.play = Inbox::PlayCommand::none;
        if (play == Inbox::PlayCommand::start) plan_.swap(inbox_.plan);
        playback_speed_ = inbox_.play_speed;
        // Why the station itself stopped it (a scene edit across the path ahead); a start clears it.
        if (play == Inbox::PlayCommand::stop) work_.playback_reason = inbox_.play_reason;
        if (play == Inbox::PlayCommand::start) work_.playback_reason[0] = '\0';
        inbox_.play_reason[0] = '\0';
      }
      active_.stop_generation = inbox_.stop_generation;
      active_.source = inbox_.source;
      active_.mapping = inbox_.mapping;
      active_.device_mapping = inbox_.device_mapping;
      active_.scale = inbox_.scale;
      active_.clutch_request = inbox_.clutch_request;
      active_.clutch_engage = inbox_.clutch_engage;
    }
  }
  if (new_fixtures) servo_->set_fixtures(std::move(active_.fixtures));  // allocates: only on a scene edit
  if (active_.checker_dirty && active_.checker) {  // allocates (a workspace): only on a scene edit
    guard_ = std::make_unique<CollisionGuard>(std::move(active_.checker));
    servo_->set_guard(guard_.get());
  }
  active_.checker_dirty = false;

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
    motion::OperatorInput none;
    if (input_engaged_) input_disengage(none, now, "not armed (disarmed, e-stopped or the link lost)");
    input_tick(now, dt, none, false);
    settle_jaw();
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
      if (input_engaged_) input_disengage(in, now, "stopped (stop, an e-stop or the lease lost)");
    }
    if (active_.has_input) {
      in = active_.input;
      active_.has_input = false;
    }
    input_tick(now, dt, in, true);  // a device source that drives replaces the input
    settle_jaw();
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
    // A checked path keeps its own timing (slowing it would let the player run ahead and the
    // arm cut its corners); the guard still stops it before contact.
    if (guard_) servo_->set_guard_slowing(!(playback_ != PlaybackState::idle && plan_ && plan_->checked));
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
  if (const std::optional<GripperJoint>& jaw = model_.gripper()) {
    // The servo's measured angle back to an opening (the inverse of the pulses' map in step 4).
    double open_measured = active_.gripper_open;
    const int ch = calibration_.gripper_channel;
    const double span_deg = options_.gripper_open_servo_deg - options_.gripper_closed_servo_deg;
    if (meas_valid && ch >= 0 && st.current_us[static_cast<size_t>(ch)] > 0 && span_deg != 0)
      open_measured = (calibration_.servo_deg_from_pulse(st.current_us[static_cast<size_t>(ch)]) - options_.gripper_closed_servo_deg) / span_deg;
    work_.has_jaw = true;
    work_.jaw_commanded = jaw->value_at(active_.gripper_open);
    work_.jaw_measured = jaw->value_at(open_measured);
    const size_t f = static_cast<size_t>(jaw->frame);
    work_.T_base_jaw_commanded = Pose3x4::from(fk_cmd.T_base_link[f] * jaw->T_frame_jaw(work_.jaw_commanded));
    work_.T_base_jaw_measured = Pose3x4::from(fk_measured_.T_base_link[f] * jaw->T_frame_jaw(work_.jaw_measured));
  }
  const size_t frames = std::min(fk_cmd.T_base_link.size() + 1, work_.frames_commanded.size());
  work_.frame_count = static_cast<int>(frames);
  for (size_t f = 0; f + 1 < frames; ++f) {
    work_.frames_commanded[f] = Pose3x4::from(fk_cmd.T_base_link[f]);
    work_.frames_measured[f] = Pose3x4::from(fk_measured_.T_base_link[f]);
  }
  if (guard_) {
    const auto t_guard = Clock::now();
    const planning::Clearance& c = guard_->clearance_at(q_cmd);
    work_.clearance_mm = c.distance_mm;
    work_.clearance_contact = c.contact;
    for (int k = 0; k < 3; ++k) {
      work_.clearance_a_mm[static_cast<size_t>(k)] = c.point_a_mm[k];
      work_.clearance_b_mm[static_cast<size_t>(k)] = c.point_b_mm[k];
    }
    guard_->describe(c.pair, work_.clearance_between);
    work_.clearance_cycle_us = std::chrono::duration<double, std::micro>(Clock::now() - t_guard).count();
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
  snap_.store(work_);  // wait-free: the loop never waits for a reader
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
  return snap_.load();
}

bool Station::wait_for(const std::function<bool(const StationSnapshot&)>& pred, std::chrono::milliseconds timeout) const {
  if (options_.manual_loop) return pred(snap_.load());  // nobody else publishes: no waiting
  const auto until = Clock::now() + timeout;
  // The mutex only parks waiters: the loop notifies without it, so a wake-up it misses is
  // caught at the next cycle's notify (or the timeout).
  std::unique_lock lock(snap_mu_);
  const std::uint64_t after = snap_.load().seq;
  return snap_cv_.wait_until(lock, until, [&] {
    const StationSnapshot s = snap_.load();
    return s.seq > after && pred(s);
  });
}

std::uint64_t Station::state_seq() {
  return snap_.load().seq;
}

void Station::scene_changed() {
  std::vector<motion::Fixture> f;
  std::shared_ptr<const planning::CollisionChecker> checker;
  if (collision_model_) checker_ = checker = std::make_shared<const planning::CollisionChecker>(collision_model_, scene_obstacles(scene_));
  {
    std::lock_guard lock(inbox_mu_);
    f = scene_.fixtures(inbox_.mode == Mode::constrained);
    inbox_.fixtures = std::move(f);
    inbox_.fixtures_dirty = true;
    if (checker) {
      inbox_.checker = checker;
      inbox_.checker_dirty = true;
    }
  }
  scene_version_.fetch_add(1);
  // The playing path against the new scene, on the planning thread (not under scene_mu_, which
  // the state's readers take; a long path on mesh arms takes a while to check). Queue full or
  // stopping: the clearance guard still stops the arm before contact.
  if (checker && planner_jobs_ && snapshot().playback != PlaybackState::idle)
    (void)planner_jobs_->post([this, checker](bool run) {
      if (run) recheck_started_path(*checker);
    });
}

void Station::post_input(const motion::OperatorInput& in, std::uint64_t epoch) {
  std::lock_guard lock(inbox_mu_);
  // Under inbox_mu_: an e-stop bumps the epoch before its post_stop takes this lock, so an input
  // posted after that stop sees the new epoch, and one posted before is cleared by it.
  if (epoch != estop_epoch_.load()) voided("motion input");
  inbox_.input = in;
  inbox_.has_input = true;
}

void Station::post_stop(std::string_view reason) {
  std::lock_guard lock(inbox_mu_);
  inbox_.has_input = false;
  inbox_.play = Inbox::PlayCommand::stop;
  inbox_.stop_generation += 1;
  const std::size_t n = std::min(reason.size(), inbox_.play_reason.size() - 1);
  std::copy_n(reason.data(), n, inbox_.play_reason.data());
  inbox_.play_reason[n] = '\0';
}

void Station::on_lease_lost() { post_stop(); }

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

}  // namespace telearm::station
