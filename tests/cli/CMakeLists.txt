# The telearm CLI run as a real subprocess (label: cli).
telearm_test(telearm_cli_tests LABELS cli SOURCES kinematics_cli_test.cpp recording_cli_test.cpp station_cli_test.cpp LIBS telearm_kinematics telearm_station nlohmann_json::nlohmann_json)
target_compile_definitions(telearm_cli_tests PRIVATE TELEARM_CLI="$<TARGET_FILE:telearm>")
add_dependencies(telearm_cli_tests telearm)
telearm_test(telearm_json_line_scanner_tests LABELS unit SOURCES json_line_scanner_test.cpp LIBS nlohmann_json::nlohmann_json)
target_include_directories(telearm_json_line_scanner_tests PRIVATE ${PROJECT_SOURCE_DIR}/apps/telearm)
telearm_test(telearm_urdf_cli_tests LABELS cli SOURCES urdf_cli_test.cpp LIBS telearm_kinematics nlohmann_json::nlohmann_json fmt::fmt)
target_compile_definitions(telearm_urdf_cli_tests PRIVATE TELEARM_CLI="$<TARGET_FILE:telearm>"
                                                          TELEARM_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
add_dependencies(telearm_urdf_cli_tests telearm)
telearm_test(telearm_station_urdf_cli_tests LABELS cli SOURCES station_urdf_cli_test.cpp LIBS telearm_kinematics nlohmann_json::nlohmann_json)
target_compile_definitions(telearm_station_urdf_cli_tests PRIVATE TELEARM_CLI="$<TARGET_FILE:telearm>"
                                                                  TELEARM_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
add_dependencies(telearm_station_urdf_cli_tests telearm)
# LeRobot calibration files: calibrate --import-lerobot / --export-lerobot, --calibration LEROBOT.json.
telearm_test(telearm_lerobot_cli_tests LABELS cli SOURCES lerobot_cli_test.cpp LIBS nlohmann_json::nlohmann_json)
target_compile_definitions(telearm_lerobot_cli_tests PRIVATE TELEARM_CLI="$<TARGET_FILE:telearm>")
add_dependencies(telearm_lerobot_cli_tests telearm telearm-bussim)
