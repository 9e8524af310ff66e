#include "telearm/api/replies.hpp"

#include <cmath>

#include <utility>

namespace telearm::api {

using nlohmann::json;

const char* to_string(ErrorCode c) noexcept {
  switch (c) {
    case ErrorCode::bad_message: return "bad_message";
    case ErrorCode::no_lease: return "no_lease";
    case ErrorCode::bad_state: return "bad_state";
    case ErrorCode::device: return "device";
    case ErrorCode::not_found: return "not_found";
    case ErrorCode::voided: return "voided";
    case ErrorCode::busy: return "busy";
    case ErrorCode::rate_limited: return "rate_limited";
    case ErrorCode::timeout: return "timeout";
    case ErrorCode::no_path: return "no_path";
    case ErrorCode::stale_input: return "stale_input";
  }
  return "?";
}

std::vector<ErrorCode> error_codes() {
  return {ErrorCode::bad_message, ErrorCode::no_lease, ErrorCode::bad_state, ErrorCode::device, ErrorCode::not_found,
          ErrorCode::voided,      ErrorCode::busy,     ErrorCode::rate_limited, ErrorCode::timeout, ErrorCode::no_path,
          ErrorCode::stale_input};
}

Reply Reply::success(json id, json fields) {
  Reply r;
  r.id = std::move(id);
  r.fields = fields.is_object() ? std::move(fields) : json::object();
  return r;
}

Reply Reply::failure(json id, ErrorCode code, std::string error) {
  Reply r;
  r.id = std::move(id);
  r.ok = false;
  r.code = code;
  r.error = std::move(error);
  return r;
}

json encode(const Reply& r) {
  json j = r.fields.is_object() ? r.fields : json::object();
  j["type"] = "reply";
  if (!r.id.is_null()) j["id"] = r.id;
  else j.erase("id");
  j["ok"] = r.ok;
  if (!r.ok) {
    j["code"] = to_string(r.code.value_or(ErrorCode::bad_message));
    j["error"] = r.error;
  }
  return j;
}

json encode(const EstopConfirmed& m) {
  json j = {{"type", "estop_confirmed"}, {"ok", m.ok}};
  if (!m.ok) j["error"] = m.error;
  if (!m.id.is_null()) j["id"] = m.id;
  return j;
}

json encode(const LinkReport& m) {
  auto num = [](double v) { return v < 0 ? json(nullptr) : json(std::round(v * 10) / 10); };
  return {{"type", "link"},
          {"rtt_ms", num(m.rtt_ms)},
          {"rtt_min_ms", num(m.rtt_min_ms)},
          {"jitter_ms", std::round(m.jitter_ms * 10) / 10},
          {"stale_after_ms", std::round(m.stale_after_ms)},
          {"speed_scale", std::round(m.speed_scale * 1000) / 1000},
          {"last_age_ms", num(m.last_age_ms)},
          {"dropped_old", m.dropped_old},
          {"dropped_out_of_order", m.dropped_out_of_order}};
}

json encode(const LeaseChanged& m) { return {{"type", "lease"}, {"holder", m.holder ? json(m.holder) : json(nullptr)}}; }

json encode(const ScenePush& m) { return {{"type", "scene"}, {"scene", m.scene}}; }

json encode(const Welcome& w) {
  json j = {{"type", "welcome"},
            {"api", w.api},
            {"model", w.model},
            {"scene", w.scene},
            {"robot", w.robot},
            {"backend", w.backend},
            {"firmware", w.firmware},
            {"telemetry_hz", w.telemetry_hz},
            {"rate_hz", w.rate_hz},
            {"modes", w.modes},
            {"recording_available", w.recording_available},
            {"planning", w.planning},
            {"input", w.input},
            {"grasped", w.grasped ? json(*w.grasped) : json(nullptr)}};
  if (w.client) j["client"] = *w.client;
  if (!w.id.is_null()) j["id"] = w.id;
  return j;
}

json addressed(json welcome, std::uint64_t client, const json& id) {
  welcome["client"] = client;
  if (!id.is_null()) welcome["id"] = id;
  else welcome.erase("id");
  return welcome;
}

}  // namespace telearm::api
