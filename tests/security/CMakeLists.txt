# tests/security: the security and fault suite (label security). Each case replays an attack or a
# device failure against `telearm run --robot avrsim` (the real firmware in simavr) as a real
# subprocess, over real loopback connections. Needs the firmware ELF and the simulator.
if(NOT TELEARM_FIRMWARE_ELF OR NOT TARGET telearm-avrsim OR NOT TARGET telearm_firmware)
  message(STATUS "tests/security: firmware or telearm-avrsim missing, security suite skipped")
  return()
endif()
telearm_test(telearm_security_tests LABELS security
  SOURCES station_security_test.cpp
  LIBS telearm_station Boost::boost Boost::system nlohmann_json::nlohmann_json)
target_include_directories(telearm_security_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/tests/unit/server ${PROJECT_SOURCE_DIR}/tests/support)
target_compile_definitions(telearm_security_tests PRIVATE TELEARM_CLI="$<TARGET_FILE:telearm>"
                                                          TELEARM_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
add_dependencies(telearm_security_tests telearm telearm-avrsim telearm_firmware)
