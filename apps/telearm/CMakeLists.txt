# The `telearm` command line: one executable, one file per group of subcommands.
add_executable(telearm main.cpp kinematics_commands.cpp recording_commands.cpp link_commands.cpp station_commands.cpp calibrate_command.cpp api_commands.cpp
               devtools_commands.cpp input_options.cpp resources.cpp serial_ports.cpp)
target_link_libraries(telearm PRIVATE telearm_api telearm_kinematics telearm_station telearm_backends telearm_server telearm_link
                      telearm_input_pot_leader telearm_input_bus telearm_input_imu CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json)
# The camera view (telearm run --camera) when the FFmpeg libraries were found (src/telearm/camera).
if(TARGET telearm_camera)
  target_link_libraries(telearm PRIVATE telearm_camera)
  target_compile_definitions(telearm PRIVATE TELEARM_HAVE_CAMERA=1)
endif()
telearm_warnings(telearm)
telearm_unity(telearm)
telearm_sanitized_glue(telearm)
# Resources (resources.hpp): the installed layout relative to bin/, else this build tree's own
# paths: the UI built into web/dist (npm run build), models/, the firmware and the simulator.
file(RELATIVE_PATH telearm_install_data_rel ${CMAKE_INSTALL_FULL_BINDIR} ${CMAKE_INSTALL_FULL_DATADIR}/telearm)
target_compile_definitions(telearm PRIVATE
  TELEARM_VERSION="${PROJECT_VERSION}"
  TELEARM_INSTALL_DATA_REL="${telearm_install_data_rel}"
  TELEARM_WEB_DIR_DEFAULT="${PROJECT_SOURCE_DIR}/web/dist"
  TELEARM_MODELS_DIR_DEFAULT="${PROJECT_SOURCE_DIR}/models"
  TELEARM_FIRMWARE_ELF_DEFAULT="${CMAKE_BINARY_DIR}/firmware/telearm_fw.elf"
  TELEARM_AVRSIM_EXE_DEFAULT="${CMAKE_BINARY_DIR}/apps/telearm-avrsim/telearm-avrsim")
