# station/: the Station core (control loop, state machine, modes, scene), calibration, the
# recorder, and (telearm_backends) the robot backends it drives.
find_package(SQLite3 REQUIRED)
add_library(telearm_station calibration.cpp recorder.cpp scene.cpp json_fields.cpp station.cpp script_runner.cpp)
target_include_directories(telearm_station PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_station PUBLIC telearm_model telearm_motion nlohmann_json::nlohmann_json SQLite::SQLite3 Threads::Threads PRIVATE fmt::fmt)
telearm_warnings(telearm_station)
