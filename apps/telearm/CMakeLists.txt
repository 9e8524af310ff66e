# The `telearm` command line: one executable, one file per group of subcommands.
add_executable(telearm main.cpp kinematics_commands.cpp recording_commands.cpp)
target_link_libraries(telearm PRIVATE telearm_kinematics telearm_station CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json)
telearm_warnings(telearm)
