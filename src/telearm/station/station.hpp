// The Station: owns the robot model, the calibration, the scene, the robot backend and the
// commanded / measured state, and runs the supervisory control loop (docs/thesis.md §1, §3; docs/api.md).
//
// Threading (docs/teleoperation.md "Station"):
//  - one control thread at a fixed rate (default 100 Hz, up to 1 kHz): reads the backend's
//    status, takes the latest operator intent, runs the waypoint player, one TeleopServo step,
//    calibration to pulses, backend->send_pulses (latest-value, never blocks), publishes a plain
//    snapshot and hands a sample to the recorder's queue. It never waits on a command, a client
//    or I/O: it only try-locks the inbox (a contended tick reuses the last intent) and copies
//    plain data. It allocates only when the operator edits the scene (new fixtures).
//  - any number of command threads (the server's worker, the script runner, tests) call
//    handle() / handle_async(): they parse and validate, build trajectories, and post intent
//    to the inbox. Slow work never runs there: arm, disarm and reset go to the device thread
//    (they wait for the device), `sessions`, `replay` loading and `calibration_save` to the
//    storage thread; their replies come from there (handle() waits for them).
//  - the e-stop (estop_now, from any thread, e.g. the server's I/O strand): latches the station
//    and bumps the e-stop epoch at once, then the e-stop thread sends the device ESTOP — never
//    behind device_mu_ or a queued command. Every message stamped with an older epoch that has
//    not run yet is void (reply code "voided"); a reset or arm that was talking to the device
//    when the e-stop came does not clear the latch and sends the device ESTOP again.
//  - readers (server push, script output) copy the latest snapshot from a seqlock: the control
//    loop publishes it wait-free and never waits for a reader.
//
// State machine: CONNECTING -> IDLE <-> ARMED -> MOVING <-> HOLD; ESTOP from anywhere, latched
// until `reset`; LINK_LOST when the device is gone or its watchdog fired — the station never
// re-arms by itself (after a reconnection the device is disarmed and the state is IDLE).
#pragma once

#include "telearm/api/commands.hpp"
#include "telearm/input/clutch.hpp"
#include "telearm/kinematics/ik_analytic.hpp"
#include "telearm/model/robot_model.hpp"
#include "telearm/motion/coupling.hpp"
#include "telearm/motion/teleop_servo.hpp"
#include "telearm/motion/trajectory.hpp"
#include "telearm/server/station_api.hpp"
#include "telearm/station/calibration.hpp"
#include "telearm/station/input_hub.hpp"
#include "telearm/station/job_thread.hpp"
#include "telearm/station/robot_backend.hpp"
#include "telearm/station/scene.hpp"
#include "telearm/station/seqlock.hpp"

#include <nlohmann/json.hpp>

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace telearm {
class Recorder;
}
namespace telearm::planning {
class CollisionModel;
class CollisionChecker;
class Planner;
struct PlannerOptions;
}

namespace telearm::station {
namespace detail {
class CollisionGuard;
}

enum class StationState : std::uint8_t { connecting, idle, armed, moving, hold, estop, link_lost };
enum class Mode : std::uint8_t { direct, inverse, restricted, constrained, trajectory, planned };
enum class PlaybackState : std::uint8_t { idle, playing, paused };
const char* to_string(StationState s) noexcept;  // "IDLE", ...
const char* to_string(Mode m) noexcept;           // "direct", ...
const char* to_string(PlaybackState s) noexcept;

struct StationOptions {
  double rate_hz = 100;              // control rate, 1..1000
  motion::ServoLimits limits;        // joint ranges are further narrowed to the calibration's
  double gripper_closed_servo_deg = 30, gripper_open_servo_deg = 150;
  double grasp_distance_mm = 40;     // grasp an object whose origin is this close to the tool
  std::string recording_db;          // SQLite file for `record`; empty: recording unavailable
  std::string robot;                 // how the robot was selected ("avrsim", "serial:/dev/...")
  double telemetry_hz = 50;          // advertised in `welcome` (the server pushes at this rate)
  double playback_speed_mm_s = 80, playback_angular_deg_s = 60;  // task-space playback limits at speed 1
  std::string calibration_path;      // where `calibration_save` writes; empty: saving is refused
  // Collision geometry (src/telearm/planning): where the model's mesh files are (the URDF's
  // directory; CollisionModelOptions::mesh_dir), and whether the control loop guards the arm
  // with it (the clearance guard: limits.clearance_slow_mm / clearance_stop_mm) and `plan` can
  // run. Off: the capsule keep-out checks alone, as before the planning layer.
  std::string mesh_dir;
  bool collision = true;
  // Tests: no control thread — start() connects and returns, and each step() runs one control
  // cycle; with `clock_s` the station's time is the caller's (deterministic, no sleeping). The
  // command side then does not wait for the loop to show a change (there is no loop to wait for).
  bool manual_loop = false;
  std::function<double()> clock_s;   // seconds; empty: the steady clock since construction
};

constexpr int kMaxFrames = kMaxDof + 2;  // base, every link frame, tool

/// What the control loop publishes every cycle: plain data (trivially copyable: a seqlock copies it).
struct StationSnapshot {
  std::uint64_t seq = 0;
  double t_s = 0;
  StationState state = StationState::connecting;
  Mode mode = Mode::direct;
  motion::StepStatus step = motion::StepStatus::holding;
  Reachability reachability = Reachability::exact;
  double residual_mm = 0, residual_rad = 0, speed_scale = 1, manipulability = 0;
  int dof = 0;
  std::array<double, kMaxDof> q_commanded_rad{}, q_measured_rad{};
  bool measured_valid = false;  // q_measured comes from the device (else it mirrors the command)
  double gripper_open = 0;
  // The model's jaw joint (RobotModel::gripper(); has_jaw false without one): its value (rad or
  // mm) from the commanded opening and from the gripper servo's measured pulse (the command's
  // when there is no measurement), and the jaw link's frame on the commanded and measured arm.
  bool has_jaw = false;
  double jaw_commanded = 0, jaw_measured = 0;
  Pose3x4 T_base_jaw_commanded, T_base_jaw_measured;
  int frame_count = 0;
  std::array<Pose3x4, kMaxFrames> frames_commanded{}, frames_measured{};
  Pose3x4 T_base_tool_commanded, T_base_tool_measured;
  BackendStatus backend;
  PlaybackState playback = PlaybackState::idle;
  int playback_index = 0, playback_count = 0;
  double playback_speed = 1, playback_t_s = 0, playback_duration_s = 0;
  std::array<char, 160> playback_reason{};  // why the station itself stopped the last playback ("" otherwise)
  bool recording = false;
  std::int64_t recording_session = 0;
  std::uint64_t overruns = 0, ticks = 0;
  double cycle_p99_us = 0, cycle_max_us = 0, jitter_p99_us = 0;
  double rate_hz = 0;                // measured over the last 100 cycles (0 until then)
  // The commanded arm's closest pair (the clearance guard's geometry): distance infinite when
  // nothing is there to measure (no obstacle, no checked self pair) or collision is off.
  double clearance_mm = INFINITY;
  bool clearance_contact = false;
  std::array<double, 3> clearance_a_mm{}, clearance_b_mm{};
  std::array<char, 160> clearance_between{};  // "link 'x' and obstacle 'y'" (NUL-terminated)
  double clearance_cycle_us = 0;     // the guard's share of the last cycle
  std::uint64_t pulses_refused = 0;  // commanded q outside what the calibration can send
  // The input sources (input_hub.hpp, docs/input.md): which drives, its clutch, its scale.
  InputSource input_source = InputSource::browser;
  bool input_engaged = false;
  input::FollowStatus input_status = input::FollowStatus::disengaged;
  bool input_stale = false;            // the selected device source has no fresh sample
  double input_scale = 1;
  input::JointFollower::Mapping input_mapping = input::JointFollower::Mapping::absolute;
  input::OrientationMapping input_device_mapping = input::OrientationMapping::orientation;  // imu, phone
  double input_error_rad = 0;          // leader: the largest |leader - follower| now
  int input_error_joint = -1;
  std::uint64_t input_clutch_seen = 0;  // the last clutch request the loop has acted on
  std::array<char, 160> input_reason{};  // why it last disengaged or refused to engage
  std::array<bool, kInputSources> input_available{};
  std::array<double, kInputSources> input_age_s{};  // since the source's newest sample; < 0: none yet
  std::array<std::uint64_t, kInputSources> input_samples{};
  std::array<std::uint64_t, kInputSources> input_errors{};  // the hub's device errors (refused samples included)
  std::array<std::array<char, 160>, kInputSources> input_last_error{};  // the newest of them; "" for none
  struct Transition {
    double t_s = 0;
    StationState from = StationState::connecting, to = StationState::connecting;
  };
  std::array<Transition, 16> transitions{};  // the latest state changes, a ring
  std::uint64_t transition_count = 0;         // changes since start; slot = count % 16
};

class Station final : public server::StationApi {
 public:
  /// Throws std::invalid_argument when the calibration does not fit the model, the model is not
  /// one the servo loop supports, or the options are out of range.
  Station(RobotModel model, Calibration calibration, std::unique_ptr<RobotBackend> backend,
          StationOptions options = {}, Scene scene = {});
  ~Station() override;
  Station(const Station&) = delete;
  Station& operator=(const Station&) = delete;

  /// Connects the backend (bounded by `connect_timeout`; throws BackendError) and starts the
  /// control thread.
  void start(std::chrono::milliseconds connect_timeout = std::chrono::milliseconds(10000));
  /// Disarms (best effort) and stops the control thread. Idempotent.
  void stop();
  /// One control cycle now (StationOptions::manual_loop only; throws std::logic_error otherwise):
  /// the backend's status, the intent, the servo step, the pulses, the snapshot — what the
  /// control thread does each period, at the injected clock's time.
  void step();

  // server::StationApi
  nlohmann::json welcome() override;
  nlohmann::json state() override;
  std::uint64_t state_seq() override;
  nlohmann::json scene() override;
  std::uint64_t scene_version() override;
  int dof() override { return dof_; }
  nlohmann::json handle(const nlohmann::json& message) override;
  /// A decoded message, answered when its reply exists (handle() after decoding; the script
  /// runner, which decodes itself). Blocks as handle() does.
  nlohmann::json handle(const api::Message& message);
  void on_lease_lost() override;
  std::uint64_t estop_epoch() override { return estop_epoch_.load(); }
  std::uint64_t estop_now(EstopConfirmed confirmed) override;
  void handle_async(const api::Message& message, std::uint64_t epoch, std::function<void(nlohmann::json)> done) override;

  /// Before start(): the device behind an input source (leader or imu), started with the
  /// station; a device that cannot start makes start() throw.
  void add_input_device(InputSource source, std::unique_ptr<input::InputDevice> device) { inputs_.add_device(source, std::move(device)); }
  [[nodiscard]] InputHub& inputs() noexcept { return inputs_; }
  /// Before start(): an orientation source's reference frame (imu, phone; docs/input-imu.md
  /// "Reference frames"). Defaults: the imu zup, the phone its W3C frame; both take the heading
  /// at engage.
  void set_input_frame(InputSource source, const input::OrientationFrame& frame) noexcept { input_frames_[static_cast<std::size_t>(source)] = frame; }

  [[nodiscard]] StationSnapshot snapshot() const;
  /// Waits until a snapshot newer than now satisfies pred (or the timeout passes).
  bool wait_for(const std::function<bool(const StationSnapshot&)>& pred, std::chrono::milliseconds timeout) const;
  [[nodiscard]] const RobotModel& model() const noexcept { return model_; }
  [[nodiscard]] const Calibration& calibration() const noexcept { return calibration_; }
  [[nodiscard]] RobotBackend& backend() noexcept { return *backend_; }
  static nlohmann::json state_to_json(const StationSnapshot& s, const RobotModel& model);

 private:
  struct Plan;  // a prepared trajectory (waypoints, a recorded session or a planned path)
  struct PlannedPath;  // the last `plan`'s result (station_planning.cpp)

  // What command threads hand to the control thread.
  struct Inbox {
    bool has_input = false;
    motion::OperatorInput input;
    Mode mode = Mode::direct;
    double gripper_open = 0.5;
    bool fixtures_dirty = false;
    std::vector<motion::Fixture> fixtures;
    bool checker_dirty = false;
    std::shared_ptr<const planning::CollisionChecker> checker;  // the scene's, for the guard
    std::shared_ptr<const Plan> plan;  // set with a play command
    enum class PlayCommand { none, start, pause, resume, stop } play = PlayCommand::none;
    double play_speed = 1;
    std::array<char, 160> play_reason{};  // with a stop the station itself made: why ("" otherwise)
    std::uint64_t stop_generation = 0;  // bumped by stop / lease loss: drop held velocity inputs
    InputSource source = InputSource::browser;
    input::JointFollower::Mapping mapping = input::JointFollower::Mapping::absolute;
    input::OrientationMapping device_mapping = input::OrientationMapping::orientation;  // imu, phone
    std::array<double, kInputSources> scale{1, 1, 1, 1};
    std::uint64_t clutch_request = 0;  // bumped by every clutch message (and input_select: disengage)
    bool clutch_engage = false;
  };
  /// The selected device source's newest sample through the clutch (control thread): the
  /// servo's input for this cycle, or none. Engages, disengages and fills work_'s input fields.
  void input_tick(double now_s, double dt_s, motion::OperatorInput& in, bool armed);
  void input_disengage(motion::OperatorInput& in, double now_s, std::string_view why) noexcept;
  /// After input_tick, before the servo's step: the cycle's jaw opening (the leader's gripper
  /// while it drives it) and the clearance guard's jaw there, once a cycle.
  void settle_jaw() noexcept;
  /// Browser messages that move the arm are refused while another source drives.
  void require_browser_drives(std::string_view type) const;

  void control_loop();
  void tick(double now_s, double dt_s);
  double last_step_s_ = -1;  // step(): the previous cycle's time
  // Every message's handler, one overload per api:: command (station_commands.cpp): a message
  // type the registry gains without a handler does not compile.
  struct Commands;
  /// Runs a decoded message on the caller's thread, or posts it to the device or storage thread
  /// (the registry's `runs`); `done` gets the reply.
  void run(const api::Message& m, std::uint64_t epoch, std::function<void(nlohmann::json)> done);
  /// Throws std::invalid_argument naming `where` when deg is outside the joint's range.
  void check_joint_deg(std::string_view where, std::size_t joint, double deg, std::string_view field = "deg") const;
  /// Motion (inputs, trajectories, planned paths) needs ARMED, HOLD or MOVING, and no e-stop
  /// latched since the last snapshot; throws CommandError bad_state naming `type` otherwise.
  void require_armed(std::string_view type) const;
  /// Hands a prepared plan to the control loop (mode trajectory), unless an e-stop came since
  /// `epoch` or the station is not armed.
  void start_plan(std::string_view type, std::shared_ptr<Plan> plan, double speed, std::uint64_t epoch, Mode mode = Mode::trajectory);
  /// Posts a motion input; throws CommandError "voided" when an e-stop came since `epoch`.
  void post_input(const motion::OperatorInput& in, std::uint64_t epoch);
  void post_stop(std::string_view reason = {});  // reason: when the station itself stops a playback (the state's trajectory.reason)
  void estop_loop();  // the e-stop thread: ESTOP to the device, confirmations, the event
  // A scene edit while a checked path plays: the path ahead checked against the new scene, and
  // the playback stopped (decelerating where it is) when it collides, saying why.
  void recheck_started_path(const planning::CollisionChecker& checker);
  void scene_changed();  // with scene_mu_ held: new fixtures and checker to the inbox, version++
  // Planning (station_planning.cpp): on the planner thread.
  std::shared_ptr<const planning::CollisionChecker> current_checker() const;  // takes scene_mu_
  nlohmann::json plan_command(const api::PlanPath& c, std::string_view type, std::uint64_t epoch);
  nlohmann::json execute_command(std::string_view type, std::uint64_t epoch);
  nlohmann::json ik_branches_command(const api::IkBranches& c);
  nlohmann::json cspace_slice_command(const api::CspaceSlice& c);
  /// The planned mode: a tool pose or joint target planned to and executed at once.
  nlohmann::json plan_and_go(const api::Command& c, std::string_view type, std::uint64_t epoch);
  /// Planned motion needs the arm armed and no planned path running (CommandError bad_state).
  void require_ready_to_plan_motion(std::string_view type) const;
  /// The planned mode's waypoint playback: every leg planned, then played as one path.
  nlohmann::json plan_waypoints(const api::Play& c, std::string_view type, std::uint64_t epoch);
  /// A planner over the current scene (its checker padded by half the stop distance), with the
  /// playback's joint limits filled into `po`. Throws CommandError when collision is off.
  std::unique_ptr<planning::Planner> make_planner(std::string_view type, planning::PlannerOptions& po) const;
  /// Keeps `waypoints` (checked) as the last plan, with its trajectory and preview.
  std::shared_ptr<const PlannedPath> store_plan(const std::vector<Eigen::VectorXd>& waypoints, const planning::PlannerOptions& po,
                                                nlohmann::json summary);
  double now_s() const;

  const RobotModel model_;
  const Calibration calibration_;
  std::unique_ptr<RobotBackend> backend_;
  const StationOptions options_;
  const int dof_;
  std::chrono::steady_clock::time_point t0_;

  // Control thread only.
  std::unique_ptr<motion::TeleopServo> servo_;
  FkWorkspace fk_measured_;
  Inbox active_;                       // the control thread's copy of the intent
  std::shared_ptr<const Plan> plan_;
  PlaybackState playback_ = PlaybackState::idle;
  double playback_t_ = 0, playback_speed_ = 1;
  bool had_motion_since_arm_ = false, ever_connected_ = false;
  std::uint64_t seen_stop_generation_ = 0;
  Eigen::VectorXd plan_q_, plan_qd_, plan_qdd_;
  std::array<double, 512> cycle_us_{}, jitter_us_{};
  std::size_t cycle_n_ = 0;
  std::chrono::steady_clock::time_point rate_window_start_{};
  StationSnapshot work_;
  input::JointFollower follower_;
  input::OrientationClutch orientation_clutch_;
  std::array<input::OrientationFrame, kInputSources> input_frames_{input::OrientationFrame{}, input::OrientationFrame{}, imu_auto_frame(),
                                                                   input::OrientationFrame::phone()};
  static input::OrientationFrame imu_auto_frame() noexcept {  // zup unless the device's format says otherwise
    input::OrientationFrame f = input::OrientationFrame::for_preset(input::FramePreset::zup);
    f.preset_from_device = true;
    return f;
  }
  InputSource engaged_source_ = InputSource::browser;
  bool input_engaged_ = false;
  std::uint64_t jumps_at_engage_ = 0;  // the engaged source's SourceSample::jumps when it engaged
  input::OrientationMapping engaged_device_mapping_ = input::OrientationMapping::orientation;  // the mapping the clutch engaged with
  bool phone_wait_release_ = false;  // after a stale or refused engage: the deadman must be let go first
  bool jaw_from_leader_ = false;      // the leader's gripper drives the jaw (until the next gripper command)
  double jaw_leader_open_ = 0, jaw_inbox_at_release_ = -1, inbox_gripper_ = 0.5;  // the gripper command as the inbox has it
  std::uint64_t seen_clutch_request_ = 0;

  mutable std::mutex inbox_mu_;
  Inbox inbox_;

  // The published snapshot: the control loop stores it wait-free, readers copy it (seqlock);
  // the mutex and condition variable only park wait_for() callers between publications.
  Seqlock<StationSnapshot> snap_;
  mutable std::mutex snap_mu_;
  mutable std::condition_variable snap_cv_;

  // The collision geometry (null when StationOptions::collision is off), built once; the
  // scene's checker is rebuilt on every scene edit (guarded by scene_mu_).
  std::shared_ptr<const planning::CollisionModel> collision_model_;
  std::shared_ptr<const planning::CollisionChecker> checker_;
  std::unique_ptr<detail::CollisionGuard> guard_;  // control thread only
  std::mutex planned_mu_;
  std::shared_ptr<const PlannedPath> planned_;     // guarded by planned_mu_
  std::shared_ptr<const Plan> started_checked_;    // the checked path last started; guarded by planned_mu_
  std::uint64_t plan_ids_ = 0;                      // guarded by planned_mu_

  mutable std::mutex scene_mu_;
  Scene scene_;
  std::atomic<std::uint64_t> scene_version_{1};
  motion::GraspCoupling coupling_;     // guarded by scene_mu_
  std::string grasped_id_;             // guarded by scene_mu_
  Eigen::Isometry3d T_tool_grasped_ = Eigen::Isometry3d::Identity();  // guarded by scene_mu_

  std::mutex waypoints_mu_;
  struct Waypoint {
    bool joint = true;
    std::vector<double> q_rad;
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  };
  std::vector<Waypoint> waypoints_;

  // The calibration procedure's pending calibration (the loop keeps running on calibration_: a
  // changed map is saved and used from the next start, so the arm never jumps under a new map).
  std::mutex calib_mu_;
  CalibrationProcedure calib_proc_{Calibration{}};  // guarded by calib_mu_

  std::mutex device_mu_;  // one device command at a time (the device thread; never the e-stop)
  // The e-stop: latched and counted together under estop_mu_ (a reset clears the latch only if
  // no e-stop came while it ran); the epoch is read lock-free by everyone who stamps messages.
  std::mutex estop_mu_;
  std::atomic<bool> estop_latched_{false};
  std::atomic<std::uint64_t> estop_epoch_{0};
  // Requests for the e-stop thread (it sends ESTOP and calls the confirmations).
  std::mutex estop_req_mu_;
  std::condition_variable estop_cv_;
  bool estop_requested_ = false, estop_thread_stop_ = false;
  std::vector<EstopConfirmed> estop_confirmations_;
  std::atomic<std::uint64_t> estops_confirmed_{0}, estops_unconfirmed_{0};
  std::thread estop_thread_;

  std::mutex recorder_mu_;
  std::unique_ptr<Recorder> recorder_;
  std::atomic<bool> recording_{false};
  std::atomic<std::int64_t> recording_session_{0};
  std::atomic<double> recording_t0_{0};

  // Slow work off the caller's thread, each in arrival order: device commands (arm, disarm,
  // reset wait for the device) and storage (SQLite scans, replay loading, calibration saves).
  // Created last, stopped first (stop() and the destructor).
  std::unique_ptr<JobThread> device_jobs_, storage_jobs_, planner_jobs_;

  std::atomic<bool> running_{false};
  std::thread control_;
  InputHub inputs_{[this] { return now_s(); }};
  std::thread housekeeping_;  // recording's events and link statistics (allocates; off the loop)
  void housekeeping_loop();
  void record_transitions_locked(const StationSnapshot& s);  // with recorder_mu_ held
  std::uint64_t transitions_recorded_ = 0;                    // guarded by recorder_mu_
};

}  // namespace telearm::station
