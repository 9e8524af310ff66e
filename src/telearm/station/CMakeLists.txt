# station/: the Station core (control loop, state machine, modes, scene), calibration, the
# recorder, and (telearm_backends) the robot backends it drives.
find_package(SQLite3 REQUIRED)
add_library(telearm_station calibration.cpp input_hub.cpp lerobot_calibration.cpp recorder.cpp scene.cpp json_fields.cpp station.cpp station_commands.cpp station_input.cpp station_json.cpp station_planning.cpp
            script_line.cpp script_runner.cpp)
target_include_directories(telearm_station PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_station PUBLIC telearm_api telearm_model telearm_motion telearm_input telearm_planning telearm_backends nlohmann_json::nlohmann_json SQLite::SQLite3 Threads::Threads PRIVATE fmt::fmt)
telearm_warnings(telearm_station)
telearm_unity(telearm_station)
telearm_sanitized_glue(telearm_station)

# Robot backends (robot_backend.hpp): sim (firmware core in-process), avrsim, serial:DEV, legacy:DEV,
# feetech:DEV, dynamixel:DEV, bussim (bus_backend.hpp).
add_library(telearm_backends robot_backend.cpp session_backend.cpp sim_device.cpp legacy_backend.cpp bus_backend.cpp)
target_include_directories(telearm_backends PUBLIC ${PROJECT_SOURCE_DIR}/src)
# telearm_firmware_host (firmware/core, header-only) is defined later in firmware/; the name
# resolves at generate time.
target_link_libraries(telearm_backends PUBLIC telearm_link telearm_bus Threads::Threads PRIVATE telearm_firmware_host)
# `bussim` finds telearm-bussim next to the program, else in this build tree.
telearm_warnings(telearm_backends)
telearm_unity(telearm_backends)
