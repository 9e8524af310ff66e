# apps/telearm-bussim: emulated Feetech or Dynamixel servos on a pty (the servo model lives in
# src/telearm/bus/emulator.cpp so tests run it in-process).
add_executable(telearm-bussim main.cpp)
target_link_libraries(telearm-bussim PRIVATE telearm_bus nlohmann_json::nlohmann_json CLI11::CLI11 util)
telearm_warnings(telearm-bussim)
telearm_sanitized_glue(telearm-bussim)
