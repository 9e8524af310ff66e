# server/: the HTTP + WebSocket server of `telearm run` (docs/api.md): static UI files, the v1
# message API on /ws, the control lease and the telemetry push, in front of a StationApi.
# Which file holds which part, and the threads: server_impl.hpp.
add_library(telearm_server STATIC
  camera_session.cpp
  dispatch.cpp
  http_session.cpp
  http_util.cpp
  input_clock.cpp
  lease.cpp
  tls.cpp
  web_server.cpp
  ws_session.cpp)
target_include_directories(telearm_server PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_server PUBLIC telearm_api nlohmann_json::nlohmann_json Threads::Threads PRIVATE Boost::boost Boost::system OpenSSL::SSL OpenSSL::Crypto)
telearm_warnings(telearm_server)
telearm_unity(telearm_server)
telearm_sanitized_glue(telearm_server)
