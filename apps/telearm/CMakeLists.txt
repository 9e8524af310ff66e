# The `telearm` command line: one executable, one file per group of subcommands.
add_executable(telearm main.cpp kinematics_commands.cpp recording_commands.cpp link_commands.cpp station_commands.cpp calibrate_command.cpp api_commands.cpp)
target_link_libraries(telearm PRIVATE telearm_api telearm_kinematics telearm_station telearm_backends telearm_server telearm_link CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json)
telearm_warnings(telearm)
# `telearm run` serves the UI built into web/dist (npm run build) unless told otherwise.
target_compile_definitions(telearm PRIVATE TELEARM_WEB_DIR_DEFAULT="${PROJECT_SOURCE_DIR}/web/dist")
