# input/: operator input devices outside the browser (issue 17; docs/input.md), each its own
# library behind the InputDevice seam (input_device.hpp), and the clutch and scaling that turn
# their samples into the servo's inputs (telearm_input).
add_library(telearm_input clutch.cpp)
target_include_directories(telearm_input PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_input PUBLIC telearm_kinematics Eigen3::Eigen)
telearm_warnings(telearm_input)

# --- serial IMU (docs/input-imu.md): the orientation line parser and the SerialImu device ---
add_library(telearm_input_imu STATIC imu_lines.cpp serial_imu.cpp)
target_include_directories(telearm_input_imu PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_input_imu PUBLIC telearm_model Eigen3::Eigen Threads::Threads PRIVATE telearm_link fmt::fmt)
telearm_warnings(telearm_input_imu)
# --- end serial IMU ---

# ---- the bus-servo leader arm (bus_leader.hpp; docs/input-bus.md) ----
add_library(telearm_input_bus STATIC bus_leader.cpp)
target_include_directories(telearm_input_bus PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_input_bus PUBLIC telearm_bus telearm_link telearm_model nlohmann_json::nlohmann_json Threads::Threads)
telearm_warnings(telearm_input_bus)

# ---- potentiometer leader arm (pot_leader.*; docs/input-pot-leader.md) -------------------------
add_library(telearm_input_pot_leader STATIC pot_leader.cpp)
target_include_directories(telearm_input_pot_leader PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_input_pot_leader PUBLIC telearm_link telearm_protocol Eigen3::Eigen
                      PRIVATE nlohmann_json::nlohmann_json)
# find_leader_firmware_elf falls back to this build tree's image (maybe not built yet).
target_compile_definitions(telearm_input_pot_leader PRIVATE
  TELEARM_LEADER_FIRMWARE_ELF_DEFAULT="${CMAKE_BINARY_DIR}/firmware/telearm_fw_leader.elf")
telearm_warnings(telearm_input_pot_leader)
telearm_sanitized_glue(telearm_input_pot_leader)
