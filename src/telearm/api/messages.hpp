// The station API's message registry (docs/api.md): every client -> station message type, once —
// its fields (name, kind, range, required or not), whether it needs the control lease, whether
// it is urgent (the e-stop), whether it only reads, and where it runs. The server decides access
// and urgency from it, the Station routes and checks messages with it, `telearm script` accepts
// exactly its messages, and `telearm api-schema` prints it as JSON Schema, from which the UI's
// TypeScript message types (web/src/api_types.ts) are generated and docs/api.md's table is
// checked (tests/unit/api). A message type not listed here does not exist.
//
//   const api::MessageSpec* spec = api::find("joint_target");
//   api::check(*spec, message, /*dof=*/5);   // throws std::invalid_argument naming the field
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace telearm::api {

/// The motion scale an input source may have (input_scale; docs/input.md).
inline constexpr double kInputScaleMin = 0.1, kInputScaleMax = 2;

/// Where a message is answered.
enum class Runs : std::uint8_t {
  server,   // the server answers it itself (hello, heartbeat, lease); the script runner too
  inline_,  // the Station, on the caller's thread (cheap: parse, validate, post to the loop)
  device,   // the Station's device thread (waits for the device: arm, disarm, reset)
  storage,  // the Station's storage thread (SQLite, files: sessions, replay, calibration_save)
  planner,  // the Station's planning thread (collision queries and planning: plan, execute, ...)
  urgent,   // the e-stop path: where it arrives, never queued
  script,   // only in `telearm script` (wait, wait_until); the server refuses it
};
const char* to_string(Runs r) noexcept;

enum class FieldKind : std::uint8_t {
  number,   // a finite number in [lo, hi]
  integer,  // an integer in [lo, hi] (hi < 0 for joint indices: dof - 1)
  string,   // 1..max_length characters
  boolean,
  choice,   // one of `choices`
  numbers,  // an array of `count` finite numbers, each |v| <= hi (count 0: one per joint)
  object,   // a JSON object, checked by its handler (a scene, a scene item)
  array,    // a JSON array of 1..count items, each checked by its handler (waypoints)
};
const char* to_string(FieldKind k) noexcept;

struct FieldSpec {
  std::string_view name;
  FieldKind kind = FieldKind::number;
  bool required = true;
  double lo = 0, hi = 0;                      // number, integer, numbers (|v| <= hi; 0: no bound)
  std::vector<std::string_view> choices = {};  // choice
  int count = 0;                              // numbers: exact length (0: dof); array: max items
  std::string_view doc = {};
};

struct MessageSpec {
  std::string_view type;
  bool needs_lease = true;  // only the lease holder may send it (the server enforces this)
  bool read_only = false;   // changes nothing: still runs after a later e-stop
  Runs runs = Runs::inline_;
  std::vector<FieldSpec> fields = {};
  std::string_view doc = {};
  bool any_fields = false;  // the e-stop: accepted whatever else it holds
};

/// Every message, in docs/api.md's order.
std::span<const MessageSpec> messages();
/// The spec of `type`, or nullptr when there is no such message.
const MessageSpec* find(std::string_view type) noexcept;

/// Fields every message may carry besides its own: "type", "id" (a string or a number, echoed
/// in the reply) and "t_s" (script time stamp, seconds >= 0).
bool is_envelope_field(std::string_view name) noexcept;

/// Checks `m` against `spec` for a model with `dof` joints: no unknown fields, every required
/// field present, every field of its kind and within its range. Throws std::invalid_argument
/// "TYPE: \"FIELD\": expected ..., got ..." naming the first problem. The e-stop passes always.
void check(const MessageSpec& spec, const nlohmann::json& m, int dof);

/// A value for an error message: its JSON type and at most ~40 bytes of it, cut between UTF-8
/// characters (every "expected ..., got ..." in the station uses it).
std::string shown(const nlohmann::json& v);

/// JSON Schema (draft 2020-12) of every client message, with the registry's facts as
/// "x-telearm-*" keywords; `dof` 0 leaves per-joint array lengths open.
nlohmann::json schema(int dof = 0);

/// TypeScript declarations for the UI (web/src/api_types.ts), generated from the registry.
std::string typescript();

}  // namespace telearm::api
