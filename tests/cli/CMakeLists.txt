# The telearm CLI run as a real subprocess (label: cli).
telearm_test(telearm_cli_tests LABELS cli SOURCES kinematics_cli_test.cpp recording_cli_test.cpp station_cli_test.cpp run_access_cli_test.cpp LIBS telearm_kinematics telearm_station nlohmann_json::nlohmann_json)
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
add_dependencies(telearm_station_urdf_cli_tests telearm telearm-bussim)

# telearm ports / flash / doctor (apps/telearm/devtools_commands.cpp). The full tree (the UI, the
# firmware, the simulator) adds the doctor and IDENTIFY cases; the ASan tree has no firmware.
telearm_test(telearm_devtools_cli_tests LABELS cli SOURCES devtools_cli_test.cpp LIBS nlohmann_json::nlohmann_json)
target_compile_definitions(telearm_devtools_cli_tests PRIVATE TELEARM_CLI="$<TARGET_FILE:telearm>")
add_dependencies(telearm_devtools_cli_tests telearm)
if(TELEARM_FIRMWARE_ELF)
  string(REGEX REPLACE "\\.elf$" ".hex" telearm_fw_hex "${TELEARM_FIRMWARE_ELF}")
  target_compile_definitions(telearm_devtools_cli_tests PRIVATE TELEARM_TEST_FIRMWARE_HEX="${telearm_fw_hex}")
  if(TARGET telearm_web)
    target_compile_definitions(telearm_devtools_cli_tests PRIVATE TELEARM_TEST_FULL_TREE=1
      TELEARM_TEST_FIRMWARE_ELF="${TELEARM_FIRMWARE_ELF}" TELEARM_TEST_AVRSIM="$<TARGET_FILE:telearm-avrsim>"
      TELEARM_TEST_WEB_DIR="${PROJECT_SOURCE_DIR}/web/dist")
    add_dependencies(telearm_devtools_cli_tests telearm-avrsim telearm_firmware telearm_web)
  endif()
endif()

# cmake --install into a DESTDIR and the .deb, run from there: needs everything the install
# puts in place, so only in a tree that builds the UI and the firmware (not the ASan one).
if(TELEARM_FIRMWARE_ELF AND TARGET telearm_web AND NOT TELEARM_SANITIZE)
  telearm_test(telearm_install_cli_tests LABELS cli SOURCES install_cli_test.cpp LIBS telearm_kinematics nlohmann_json::nlohmann_json)
  target_compile_definitions(telearm_install_cli_tests PRIVATE
    TELEARM_TEST_CMAKE="${CMAKE_COMMAND}" TELEARM_TEST_BUILD_DIR="${CMAKE_BINARY_DIR}" TELEARM_TEST_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    TELEARM_TEST_VERSION="${PROJECT_VERSION}" TELEARM_TEST_WEB_DIR="${PROJECT_SOURCE_DIR}/web/dist" TELEARM_TEST_FIRMWARE_HEX="${telearm_fw_hex}")
  # The .deb needs dpkg-deb and dpkg-shlibdeps (dpkg-dev, part of build-essential).
  find_program(TELEARM_DPKG_SHLIBDEPS dpkg-shlibdeps)
  if(TELEARM_DPKG_SHLIBDEPS)
    target_compile_definitions(telearm_install_cli_tests PRIVATE TELEARM_TEST_CPACK="${CMAKE_CPACK_COMMAND}")
  endif()
  add_dependencies(telearm_install_cli_tests telearm telearm-avrsim telearm-bussim telearm_firmware telearm_web)
endif()

# LeRobot calibration files: calibrate --import-lerobot / --export-lerobot, --calibration LEROBOT.json.
telearm_test(telearm_lerobot_cli_tests LABELS cli SOURCES lerobot_cli_test.cpp LIBS nlohmann_json::nlohmann_json)
target_compile_definitions(telearm_lerobot_cli_tests PRIVATE TELEARM_CLI="$<TARGET_FILE:telearm>")
add_dependencies(telearm_lerobot_cli_tests telearm telearm-bussim)
# RunInput's simulated leader (run_access_cli_test.cpp) needs the leader firmware and the simulator.
if(TARGET telearm_fw_leader AND TARGET telearm-avrsim)
  target_compile_definitions(telearm_cli_tests PRIVATE TELEARM_TEST_LEADER_FIRMWARE=1)
  add_dependencies(telearm_cli_tests telearm_fw_leader telearm-avrsim)
endif()
# RunInput's bus-servo leader runs against telearm-bussim.
target_compile_definitions(telearm_cli_tests PRIVATE TELEARM_BUSSIM_EXE="$<TARGET_FILE:telearm-bussim>")
add_dependencies(telearm_cli_tests telearm-bussim telearm)
