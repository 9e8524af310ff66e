# The `telearm` command line: one executable, one file per group of subcommands.
add_executable(telearm main.cpp kinematics_commands.cpp recording_commands.cpp link_commands.cpp station_commands.cpp calibrate_command.cpp)
target_link_libraries(telearm PRIVATE telearm_kinematics telearm_station telearm_backends telearm_server telearm_link CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json)
telearm_warnings(telearm)
# `--robot avrsim`: compile-time fallbacks for the simulator and the firmware (the program also
# looks next to itself and in the environment first; see src/telearm/link/simulated_arm.hpp).
if(TARGET telearm-avrsim OR EXISTS ${PROJECT_SOURCE_DIR}/apps/telearm-avrsim/CMakeLists.txt)
  target_compile_definitions(telearm PRIVATE TELEARM_AVRSIM_EXE_DEFAULT="${CMAKE_BINARY_DIR}/apps/telearm-avrsim/telearm-avrsim")
endif()
if(TELEARM_FIRMWARE_ELF)
  target_compile_definitions(telearm PRIVATE TELEARM_FIRMWARE_ELF_DEFAULT="${TELEARM_FIRMWARE_ELF}")
endif()
# `telearm run` serves the UI built into web/dist (npm run build) unless told otherwise.
target_compile_definitions(telearm PRIVATE TELEARM_WEB_DIR_DEFAULT="${PROJECT_SOURCE_DIR}/web/dist")
