// What the station and the server send (docs/api.md "Station → client"), as types with one
// encoder each: the reply to every message, and the pushed `welcome`, `lease`, `scene` and
// `estop_confirmed`. Error codes are an enum, so a code nobody documents cannot be sent. The
// `state` push is encoded from the control loop's snapshot (Station::state_to_json).
//
//   send(api::encode(api::Reply::failure(id, api::ErrorCode::no_lease, "...")));
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace telearm::api {

/// docs/api.md "Error codes".
enum class ErrorCode : std::uint8_t { bad_message, no_lease, bad_state, device, not_found, voided, busy, rate_limited, timeout, no_path, stale_input };
const char* to_string(ErrorCode c) noexcept;
/// Every code, in the enum's order (for the docs test).
std::vector<ErrorCode> error_codes();

/// {"type":"reply",["id"],"ok",["code","error"], ...fields}
struct Reply {
  nlohmann::json id;                 // null: none (the message had no usable id)
  bool ok = true;
  std::optional<ErrorCode> code;     // set when !ok
  std::string error;                 // when !ok: what was expected and what came
  nlohmann::json fields = nlohmann::json::object();  // the reply's own fields (item_id, sessions, ...)

  static Reply success(nlohmann::json id, nlohmann::json fields = nlohmann::json::object());
  static Reply failure(nlohmann::json id, ErrorCode code, std::string error);
};
nlohmann::json encode(const Reply& r);

/// The e-stop's second answer, when the device has confirmed it (or not).
struct EstopConfirmed {
  nlohmann::json id;  // the e-stop's id as it came (any JSON), null: none
  bool ok = true;
  std::string error;  // when !ok
};
nlohmann::json encode(const EstopConfirmed& m);

/// Pushed to every client when the control lease changes hands; holder 0: nobody.
struct LeaseChanged {
  std::uint64_t holder = 0;
};
nlohmann::json encode(const LeaseChanged& m);

/// Pushed to every client when the scene changes.
struct ScenePush {
  nlohmann::json scene;  // a scene document (docs/api.md "Scene")
};
nlohmann::json encode(const ScenePush& m);

/// Pushed to one client after each of the server's pings it answered (about 2 Hz): its link as
/// the station measures it (docs/api.md "Inputs over a real network").
struct LinkReport {
  double rtt_ms = -1, rtt_min_ms = -1;  // -1: not measured yet
  double jitter_ms = 0;
  double stale_after_ms = 0;  // the window its jogs and twists get now
  double speed_scale = 1;     // what its jogs and twists are scaled by now
  double last_age_ms = -1;    // the estimated age of its last timed message
  std::uint64_t dropped_old = 0, dropped_out_of_order = 0;
};
nlohmann::json encode(const LinkReport& m);

/// Sent on connect and in answer to `hello`.
struct Welcome {
  int api = 1;
  nlohmann::json model;                     // name, dof, joints, gripper, links, visuals
  nlohmann::json scene;
  std::string robot, backend, firmware;
  double telemetry_hz = 50, rate_hz = 100;
  std::vector<std::string> modes;
  bool recording_available = false;
  nlohmann::json planning;                  // null: no collision geometry; else algorithms, slow_within_mm, stop_at_mm
  nlohmann::json input;                     // the input sources (docs/input.md): sources, scale_min, scale_max, devices
  std::optional<std::string> grasped;       // the carried object
  std::optional<std::uint64_t> client;      // the server's connection id (added by the server)
  nlohmann::json id;                        // the hello's id when answering one
};
nlohmann::json encode(const Welcome& w);
/// The welcome a StationApi returned, addressed to one client (and a hello's id).
nlohmann::json addressed(nlohmann::json welcome, std::uint64_t client, const nlohmann::json& id);

}  // namespace telearm::api
