# input/: operator input devices outside the browser (issue 17; docs/input.md). Each device is
# its own library behind the InputDevice seam (input_device.hpp).

# --- serial IMU (docs/input-imu.md): the orientation line parser and the SerialImu device ---
add_library(telearm_input_imu STATIC imu_lines.cpp serial_imu.cpp)
target_include_directories(telearm_input_imu PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_input_imu PUBLIC telearm_model Eigen3::Eigen Threads::Threads PRIVATE telearm_link fmt::fmt)
telearm_warnings(telearm_input_imu)
# --- end serial IMU ---
