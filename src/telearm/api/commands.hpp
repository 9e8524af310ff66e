// The station API's client messages as C++ types (docs/api.md), one struct per entry of the
// registry (messages.hpp), in the registry's order, and the one decoder from JSON to them.
//
//   api::Message m = api::decode(json_message, /*dof=*/5);   // throws api::DecodeError
//   std::visit([&](const auto& cmd) { handle(cmd); }, m.command);
//
// decode() first checks the message against its MessageSpec (field names, kinds, ranges, finite
// numbers, unknown fields refused, each error naming the field, what was expected and what
// came), then reads the checked fields into the struct: a handler never sees JSON it has to
// check again. Fields of kind object/array (a scene, a scene item, a list of waypoints) stay
// JSON: their own parsers (Scene::from_json, the waypoint reader) check them, naming the item.
// tests/unit/api checks that the variant's alternatives and the registry's entries match one to
// one (same order, same type names) and that every field the spec lists is read.
#pragma once

#include "telearm/api/messages.hpp"

#include <nlohmann/json.hpp>

#include <array>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace telearm::api {

enum class LeaseAction : std::uint8_t { take, release };
enum class ModeName : std::uint8_t { direct, inverse, restricted, constrained, trajectory, planned };  // the registry's order
enum class Space : std::uint8_t { joint, task };
enum class TwistFrame : std::uint8_t { base, tool };
enum class RecordAction : std::uint8_t { start, stop };
enum class PlanAlgorithm : std::uint8_t { rrt_connect, rrt_star, prm, kpiece };  // the registry's order
enum class StateName : std::uint8_t { connecting, idle, armed, moving, hold, estop, link_lost };  // the registry's order
enum class InputSourceName : std::uint8_t { browser, leader, imu, phone };  // the registry's order
enum class InputMapping : std::uint8_t { absolute, relative, orientation, tilt };  // the registry's order

struct Vec3 {
  double x = 0, y = 0, z = 0;
};

// One struct per message; `kType` is its registry name; `kEvent` marks what the operator did
// that a recording logs as an event (motion inputs are in its samples already).
struct Hello { static constexpr std::string_view kType = "hello"; std::optional<int> api; };
struct Heartbeat { static constexpr std::string_view kType = "heartbeat"; };
struct Lease { static constexpr std::string_view kType = "lease"; LeaseAction action = LeaseAction::take; };
struct Estop { static constexpr std::string_view kType = "estop"; };
struct Reset { static constexpr std::string_view kType = "reset"; static constexpr bool kEvent = true; };
struct Arm { static constexpr std::string_view kType = "arm"; static constexpr bool kEvent = true; };
struct Disarm { static constexpr std::string_view kType = "disarm"; static constexpr bool kEvent = true; };
struct SetMode { static constexpr std::string_view kType = "mode"; static constexpr bool kEvent = true; ModeName mode = ModeName::direct; };
struct JointTarget { static constexpr std::string_view kType = "joint_target"; std::vector<double> deg; };
struct JointJog { static constexpr std::string_view kType = "joint_jog"; std::vector<double> deg_s; };
struct ToolPose { static constexpr std::string_view kType = "tool_pose"; Vec3 position_mm, zyx_deg; };
struct ToolTwist {
  static constexpr std::string_view kType = "tool_twist";
  Vec3 linear_mm_s, angular_deg_s;
  TwistFrame frame = TwistFrame::base;
};
struct Stop { static constexpr std::string_view kType = "stop"; static constexpr bool kEvent = true; };
struct Gripper { static constexpr std::string_view kType = "gripper"; double open = 0; };
struct SceneSet { static constexpr std::string_view kType = "scene_set"; static constexpr bool kEvent = true; nlohmann::json scene; };
struct SceneAdd { static constexpr std::string_view kType = "scene_add"; static constexpr bool kEvent = true; nlohmann::json item; };
struct SceneUpdate { static constexpr std::string_view kType = "scene_update"; static constexpr bool kEvent = true; std::string item_id; nlohmann::json item; };
struct SceneRemove { static constexpr std::string_view kType = "scene_remove"; static constexpr bool kEvent = true; std::string item_id; };
struct WaypointAdd { static constexpr std::string_view kType = "waypoint_add"; Space space = Space::joint; };
struct WaypointsSet { static constexpr std::string_view kType = "waypoints_set"; nlohmann::json waypoints; };
struct WaypointsClear { static constexpr std::string_view kType = "waypoints_clear"; };
struct Play {
  static constexpr std::string_view kType = "play";
  static constexpr bool kEvent = true;
  double speed = 1;
  std::optional<Space> space;  // when given, it must match the waypoints' kind
};
struct Pause { static constexpr std::string_view kType = "pause"; };
struct Resume { static constexpr std::string_view kType = "resume"; };
struct Grasp { static constexpr std::string_view kType = "grasp"; static constexpr bool kEvent = true; std::optional<std::string> item_id; };
struct Release { static constexpr std::string_view kType = "release"; static constexpr bool kEvent = true; };
struct Record { static constexpr std::string_view kType = "record"; RecordAction action = RecordAction::start; std::string note; };
struct Sessions { static constexpr std::string_view kType = "sessions"; };
struct Replay { static constexpr std::string_view kType = "replay"; static constexpr bool kEvent = true; std::int64_t session = 0; double speed = 1; };
struct CalibrationGet { static constexpr std::string_view kType = "calibration_get"; };
struct CalibrationRecord {
  static constexpr std::string_view kType = "calibration_record";
  int joint = 0;
  double ref_deg = 0;
  std::optional<double> servo_deg;  // absent: the angle the device drives the joint's servo to now
};
struct CalibrationRecordOffset {
  static constexpr std::string_view kType = "calibration_record_offset";
  int joint = 0;
  double ref_deg = 0;
  std::optional<double> servo_deg;
};
struct CalibrationClear { static constexpr std::string_view kType = "calibration_clear"; int joint = 0; };
struct CalibrationSave { static constexpr std::string_view kType = "calibration_save"; };
struct PlanPath {
  static constexpr std::string_view kType = "plan";
  // Exactly one goal: joints, or a tool pose (both of position_mm and zyx_deg).
  std::optional<std::vector<double>> joints_deg;
  std::optional<Vec3> position_mm, zyx_deg;
  PlanAlgorithm algorithm = PlanAlgorithm::rrt_connect;
  double time_budget_s = 1;
  std::int64_t seed = 1;
};
struct Execute { static constexpr std::string_view kType = "execute"; static constexpr bool kEvent = true; };
struct IkBranches { static constexpr std::string_view kType = "ik_branches"; Vec3 position_mm, zyx_deg; };
struct CspaceSlice {
  static constexpr std::string_view kType = "cspace_slice";
  int joint_x = 0, joint_y = 1;
  int cells = 48;
  std::optional<std::vector<double>> fixed_deg;
};
// Input sources (docs/input.md): which one drives, its clutch and its scale; the phone's samples.
struct InputSelect {
  static constexpr std::string_view kType = "input_select";
  static constexpr bool kEvent = true;
  InputSourceName source = InputSourceName::browser;
  std::optional<InputMapping> mapping;  // leader: absolute (mirror, the default) or relative (clutched, scaled); imu, phone: orientation (the default) or tilt (tilt-to-velocity)
};
struct Clutch { static constexpr std::string_view kType = "clutch"; static constexpr bool kEvent = true; bool engaged = false; };
struct InputScale {
  static constexpr std::string_view kType = "input_scale";
  static constexpr bool kEvent = true;
  InputSourceName source = InputSourceName::browser;
  double scale = 1;
};
struct InputSample {
  static constexpr std::string_view kType = "input_sample";
  InputSourceName source = InputSourceName::phone;
  std::array<double, 4> orientation_wxyz{1, 0, 0, 0};  // a unit quaternion (checked: norm within 1 ± 0.05)
  bool deadman = false;
};
struct Wait { static constexpr std::string_view kType = "wait"; double s = 0; };
struct WaitUntil {
  static constexpr std::string_view kType = "wait_until";
  std::optional<StateName> state;
  bool settled = false;
  double timeout_s = 10;
};

/// Every client message, in the registry's order (messages()[i] describes alternative i).
using Command = std::variant<Hello, Heartbeat, Lease, Estop, Reset, Arm, Disarm, SetMode, JointTarget, JointJog, ToolPose,
                             ToolTwist, Stop, Gripper, SceneSet, SceneAdd, SceneUpdate, SceneRemove, WaypointAdd, WaypointsSet,
                             WaypointsClear, Play, Pause, Resume, Grasp, Release, Record, Sessions, Replay, CalibrationGet,
                             CalibrationRecord, CalibrationRecordOffset, CalibrationClear, CalibrationSave, PlanPath, Execute, IkBranches,
                             CspaceSlice, InputSelect, Clutch, InputScale, InputSample, Wait, WaitUntil>;

/// A decoded message: its registry entry, the envelope (id echoed in the reply, the script's
/// time stamp) and the typed command.
/// How the server judged a motion input's timing (server/input_clock.hpp): what the station's
/// servo applies to it. The defaults are the servo's own (a local client, `telearm script`).
struct InputTiming {
  double stale_after_s = 0;  ///< velocity inputs stop this long after the last one; 0 = the servo's default
  double speed_scale = 1;    ///< velocity inputs are scaled by this (0.25..1: slower as the round trip grows)
};

struct Message {
  const MessageSpec* spec = nullptr;
  nlohmann::json id;          // null when absent; a string or a number (the e-stop: anything)
  std::optional<double> t_s;  // `telearm script` only
  // The input timing envelope (docs/api.md "Inputs over a real network"): the client's counter,
  // its send time on its own clock, and how long the input stays valid.
  std::optional<std::uint64_t> seq;
  std::optional<double> t_client_ms, ttl_ms;
  InputTiming timing;  // set by the server before the station sees the message
  Command command;
  /// The message as it came (for the recording's event log and the test fakes).
  nlohmann::json raw;

  [[nodiscard]] std::string_view type() const { return spec->type; }
  template <class T>
  [[nodiscard]] bool is() const { return std::holds_alternative<T>(command); }
};

/// Why a message could not be decoded; what() says what was expected and what came.
class DecodeError : public std::invalid_argument {
 public:
  DecodeError(std::string what, nlohmann::json id) : std::invalid_argument(std::move(what)), id_(std::move(id)) {}
  /// The message's id when it had a usable one (a string or a number), else null.
  [[nodiscard]] const nlohmann::json& id() const { return id_; }

 private:
  nlohmann::json id_;
};

/// Decodes one client message for a model with `dof` joints. Throws DecodeError when it is not
/// an object, has no string "type", names no registry message, or breaks its spec (see check()).
/// The e-stop decodes whatever else it holds.
Message decode(const nlohmann::json& m, int dof);

/// The command as a message (without id): what decode() reads back into an equal command (the
/// round trip tests/unit/api checks). For C++ clients (tests, benchmarks) that send commands.
nlohmann::json encode(const Command& c);

/// The registry's names of the variant's alternatives, in order (for the registry test).
std::vector<std::string_view> command_types();

/// Whether a recording logs the command as an operator event (its struct's kEvent).
bool is_operator_event(const Command& c) noexcept;

/// The registry entry of the command's alternative.
const MessageSpec& spec_of(const Command& c);

const char* to_string(ModeName m) noexcept;
const char* to_string(StateName s) noexcept;
const char* to_string(PlanAlgorithm a) noexcept;  // "rrt_connect", ... (the planner's names)

}  // namespace telearm::api
