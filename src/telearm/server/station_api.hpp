// The narrow interface the HTTP/WebSocket server needs from the station (docs/api.md): the
// welcome document, the latest state, and one entry point for every client message. The server
// owns access (token, Origin, the control lease) and the push rate; the station owns meaning.
// station::Station implements it; the server's own tests may implement it too.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>

namespace telearm::server {

class StationApi {
 public:
  virtual ~StationApi() = default;

  /// The `welcome` message without `client` (the server adds it). Thread-safe.
  virtual nlohmann::json welcome() = 0;

  /// The latest `state` message without `lease` (the server adds it), and its sequence number,
  /// which increases with every control-loop publication. Cheap and thread-safe: the server calls
  /// it at the push rate for all clients at once, not per client.
  virtual nlohmann::json state() = 0;
  virtual std::uint64_t state_seq() = 0;

  /// The current scene document (for the `scene` push) and a version that changes with it.
  virtual nlohmann::json scene() = 0;
  virtual std::uint64_t scene_version() = 0;

  /// Handles one client message that passed the server's access checks (the server answers
  /// `hello`, `heartbeat` and `lease` itself and only forwards lease-needing messages from the
  /// lease holder, `estop` from anyone). Returns the reply object
  /// {"type":"reply","ok":...,["code","error"],...}; never throws for bad input. May block for a
  /// bounded time (arm, e-stop): call it off the I/O threads.
  virtual nlohmann::json handle(const nlohmann::json& message) = 0;

  /// The lease holder went away (disconnect or heartbeat timeout): stop motion.
  virtual void on_lease_lost() = 0;
};

}  // namespace telearm::server
