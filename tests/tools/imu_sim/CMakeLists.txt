# tests/tools/imu_sim: telearm-imu-sim, a simulated serial IMU on a pty (docs/input-imu.md): it
# prints the pty's path, then writes orientation lines of a scripted motion at a set rate. The
# serial IMU suite (tests/unit/input) runs the real SerialImu against it. Not installed.
add_executable(telearm-imu-sim main.cpp)
target_link_libraries(telearm-imu-sim PRIVATE telearm_input_imu CLI11::CLI11 fmt::fmt util)
telearm_warnings(telearm-imu-sim)
