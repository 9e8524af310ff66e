# tests/integration: telearm-avrsim driven as a subprocess; real firmware in simavr (label
# integration). Needs avr-gcc for the known-answer fixture firmware; skipped without it.
# The Station on the SO-101 over bus servos: BusEmulator on a pty in-process, and `bussim`
# spawning telearm-bussim (no AVR toolchain needed, so registered before the check below).
if(TARGET telearm-bussim)
  telearm_test(bus_station_test
    LABELS integration
    SOURCES bus_station_test.cpp
    LIBS telearm_station telearm_backends telearm_bus telearm_model util)
  add_dependencies(bus_station_test telearm-bussim)
  target_include_directories(bus_station_test PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
  target_compile_definitions(bus_station_test PRIVATE TELEARM_BUSSIM_EXE="$<TARGET_FILE:telearm-bussim>")
endif()

find_program(TELEARM_AVR_GCC avr-gcc)
if(NOT TELEARM_AVR_GCC OR NOT TARGET telearm-avrsim)
  message(STATUS "tests/integration: avr-gcc or telearm-avrsim missing, integration tests skipped")
  return()
endif()

# Known-answer firmware: six known pulse widths, UART echo + 1 (see fixtures/pulse_fixture.c).
set(PULSE_FIXTURE_ELF ${CMAKE_CURRENT_BINARY_DIR}/fixtures/pulse_fixture.elf)
add_custom_command(
  OUTPUT ${PULSE_FIXTURE_ELF}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_CURRENT_BINARY_DIR}/fixtures
  COMMAND ${TELEARM_AVR_GCC} -mmcu=atmega328p -DF_CPU=16000000UL -Os -std=gnu11
          -Wall -Wextra -Werror -o ${PULSE_FIXTURE_ELF} ${CMAKE_CURRENT_SOURCE_DIR}/fixtures/pulse_fixture.c
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fixtures/pulse_fixture.c
  COMMENT "avr-gcc: integration test fixture pulse_fixture.elf"
  VERBATIM)
add_custom_target(telearm_pulse_fixture ALL DEPENDS ${PULSE_FIXTURE_ELF})

# Subprocess + pty helpers, for any suite that drives the simulated arm.
add_library(telearm_avrsim_testkit STATIC avrsim_process.cpp)
target_include_directories(telearm_avrsim_testkit PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(telearm_avrsim_testkit PUBLIC nlohmann_json::nlohmann_json)
telearm_warnings(telearm_avrsim_testkit)

telearm_test(avrsim_harness_test
  LABELS integration
  SOURCES avrsim_harness_test.cpp
  LIBS telearm_avrsim_testkit)
target_compile_definitions(avrsim_harness_test PRIVATE
  TELEARM_AVRSIM_EXE="$<TARGET_FILE:telearm-avrsim>"
  PULSE_FIXTURE_ELF="${PULSE_FIXTURE_ELF}")
add_dependencies(avrsim_harness_test telearm-avrsim telearm_pulse_fixture)

# The real firmware in the harness: boot, 0xFE, commanded pulses, link loss, EEPROM (needs the AVR build).
if(TELEARM_FIRMWARE_ELF AND TARGET telearm_firmware)
  telearm_test(real_firmware_in_avrsim_test
    LABELS integration
    SOURCES real_firmware_in_avrsim_test.cpp
    LIBS telearm_avrsim_testkit telearm_protocol)
  target_compile_definitions(real_firmware_in_avrsim_test PRIVATE
    TELEARM_AVRSIM_EXE="$<TARGET_FILE:telearm-avrsim>"
    TELEARM_FIRMWARE_ELF_PATH="${TELEARM_FIRMWARE_ELF}")
  add_dependencies(real_firmware_in_avrsim_test telearm-avrsim telearm_firmware)

  telearm_test(corrupted_link_test
    LABELS integration
    SOURCES corrupted_link_test.cpp
    LIBS telearm_avrsim_testkit telearm_protocol Threads::Threads)
  target_compile_definitions(corrupted_link_test PRIVATE
    TELEARM_AVRSIM_EXE="$<TARGET_FILE:telearm-avrsim>"
    TELEARM_FIRMWARE_ELF_PATH="${TELEARM_FIRMWARE_ELF}")
  add_dependencies(corrupted_link_test telearm-avrsim telearm_firmware)
endif()

# ---- link: host session, CLI and legacy backend against firmware in simavr ---------------------
# The thesis controller re-created in avr-libc (9600 baud, 0xFA + six bytes, blocking sweeps).
set(THESIS_FIRMWARE_ELF ${CMAKE_CURRENT_BINARY_DIR}/fixtures/thesis_firmware.elf)
add_custom_command(
  OUTPUT ${THESIS_FIRMWARE_ELF}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_CURRENT_BINARY_DIR}/fixtures
  COMMAND ${TELEARM_AVR_GCC} -mmcu=atmega328p -DF_CPU=16000000UL -Os -std=gnu11
          -Wall -Wextra -Werror -o ${THESIS_FIRMWARE_ELF} ${CMAKE_CURRENT_SOURCE_DIR}/fixtures/thesis_firmware.c -lm
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fixtures/thesis_firmware.c
  COMMENT "avr-gcc: integration test fixture thesis_firmware.elf"
  VERBATIM)
add_custom_target(telearm_thesis_fixture ALL DEPENDS ${THESIS_FIRMWARE_ELF})

if(TELEARM_FIRMWARE_ELF)
  set(link_defs TELEARM_AVRSIM_EXE="$<TARGET_FILE:telearm-avrsim>" TELEARM_FIRMWARE_ELF="${TELEARM_FIRMWARE_ELF}"
                THESIS_FIRMWARE_ELF="${THESIS_FIRMWARE_ELF}" TELEARM_CLI="$<TARGET_FILE:telearm>")
  telearm_test(link_session_avrsim_test LABELS integration
    SOURCES link_session_avrsim_test.cpp
    LIBS telearm_avrsim_testkit telearm_link)
  telearm_test(link_cli_avrsim_test LABELS integration
    SOURCES link_cli_avrsim_test.cpp
    LIBS telearm_avrsim_testkit)
  # Saturates the simulated UART for ~90 s: run it alone, so other suites neither slow the flat-out
  # simulator nor starve its host threads.
  add_executable(link_corruption_avrsim_test link_corruption_avrsim_test.cpp link_corrupting_proxy.cpp)
  target_link_libraries(link_corruption_avrsim_test PRIVATE telearm_avrsim_testkit telearm_link util
                        GTest::gtest GTest::gtest_main)
  telearm_warnings(link_corruption_avrsim_test)
  telearm_test_optimization(link_corruption_avrsim_test)
  gtest_discover_tests(link_corruption_avrsim_test
    PROPERTIES LABELS integration RUN_SERIAL TRUE TIMEOUT 480 DISCOVERY_TIMEOUT 60)
  target_include_directories(link_cli_avrsim_test PRIVATE ${PROJECT_SOURCE_DIR}/tests/cli)
  # The RobotBackend contract (tests/unit/station/robot_backend_contract.cpp, also run against
  # `sim` under label unit) against `avrsim` (the real firmware ELF) and `legacy:PTY` (the thesis
  # controller fixture), both in simavr.
  telearm_test(telearm_backend_contract_avrsim_tests LABELS integration
    SOURCES ${PROJECT_SOURCE_DIR}/tests/unit/station/robot_backend_contract.cpp
            ${PROJECT_SOURCE_DIR}/tests/support/allocation_counter.cpp
    LIBS telearm_backends)
  target_include_directories(telearm_backend_contract_avrsim_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
  target_compile_definitions(telearm_backend_contract_avrsim_tests PRIVATE TELEARM_CONTRACT_AVRSIM=1
    TELEARM_AVRSIM_EXE="$<TARGET_FILE:telearm-avrsim>" TELEARM_FIRMWARE_ELF="${TELEARM_FIRMWARE_ELF}"
    THESIS_FIRMWARE_ELF="${THESIS_FIRMWARE_ELF}")
  add_dependencies(telearm_backend_contract_avrsim_tests telearm-avrsim telearm_firmware telearm_thesis_fixture)
  # An avrsim backend whose simulator is killed: the loss seen at once, the dead pty never reopened.
  telearm_test(link_backend_avrsim_loss_test LABELS integration
    SOURCES link_backend_avrsim_loss_test.cpp
    LIBS telearm_avrsim_testkit telearm_backends)
  target_compile_definitions(link_backend_avrsim_loss_test PRIVATE ${link_defs})
  add_dependencies(link_backend_avrsim_loss_test telearm-avrsim telearm_firmware)
  # The thesis's obstacle experiment through `telearm script --robot avrsim`, checked on the
  # pulses simavr measured.
  telearm_test(station_obstacle_avrsim_test LABELS integration
    SOURCES station_obstacle_avrsim_test.cpp
    LIBS telearm_station telearm_kinematics fmt::fmt)
  target_include_directories(station_obstacle_avrsim_test PRIVATE ${PROJECT_SOURCE_DIR}/tests/cli)
  # Issue 15: the far side of the sphere in the planned mode through `telearm script`, on sim and
  # avrsim, every state and every measured pulse checked against the collision geometry by FCL.
  telearm_test(station_planned_script_test LABELS integration
    SOURCES station_planned_script_test.cpp
    LIBS telearm_station telearm_kinematics telearm_planning fmt::fmt)
  target_include_directories(station_planned_script_test PRIVATE ${PROJECT_SOURCE_DIR}/tests/cli)
  # ---- issue 17: the potentiometer leader (leader firmware in simavr, ADC pins via --adc-pty) ----
  if(TELEARM_LEADER_FIRMWARE_ELF AND TARGET telearm_fw_leader)
    telearm_test(pot_leader_avrsim_test LABELS integration
      SOURCES pot_leader_avrsim_test.cpp link_corrupting_proxy.cpp
      LIBS telearm_input_pot_leader telearm_link util)
    target_compile_definitions(pot_leader_avrsim_test PRIVATE TELEARM_AVRSIM_EXE="$<TARGET_FILE:telearm-avrsim>"
      TELEARM_FIRMWARE_ELF="${TELEARM_FIRMWARE_ELF}" TELEARM_LEADER_FIRMWARE_ELF="${TELEARM_LEADER_FIRMWARE_ELF}")
    add_dependencies(pot_leader_avrsim_test telearm-avrsim telearm_firmware telearm_fw_leader)
  endif()
  foreach(t link_session_avrsim_test link_cli_avrsim_test link_corruption_avrsim_test station_obstacle_avrsim_test station_planned_script_test)
    target_compile_definitions(${t} PRIVATE ${link_defs})
    add_dependencies(${t} telearm-avrsim telearm_firmware telearm_thesis_fixture telearm)
  endforeach()
endif()

# Issue 17's sources through the whole station (station_input_test.cpp): the bus-servo leader
# against the emulator and the serial IMU on a pty in every tree (the sanitizers' too, with the
# follower's logic as the sim backend); the potentiometer leader, and the follower as our
# firmware in simavr, where the firmware is built.
if(TARGET telearm-imu-sim)
  telearm_test(station_input_test LABELS integration
    SOURCES station_input_test.cpp
    LIBS telearm_input_imu telearm_input_bus telearm_bus telearm_station telearm_backends util)
  target_include_directories(station_input_test PRIVATE ${PROJECT_SOURCE_DIR}/tests ${PROJECT_SOURCE_DIR}/tests/support)
  target_compile_definitions(station_input_test PRIVATE TELEARM_IMU_SIM_EXE="$<TARGET_FILE:telearm-imu-sim>")
  add_dependencies(station_input_test telearm-imu-sim)
  if(TELEARM_FIRMWARE_ELF AND TELEARM_LEADER_FIRMWARE_ELF AND TARGET telearm_fw_leader)
    target_link_libraries(station_input_test PRIVATE telearm_input_pot_leader)
    target_compile_definitions(station_input_test PRIVATE TELEARM_AVRSIM_EXE="$<TARGET_FILE:telearm-avrsim>"
      TELEARM_FIRMWARE_ELF="${TELEARM_FIRMWARE_ELF}" TELEARM_LEADER_FIRMWARE_ELF="${TELEARM_LEADER_FIRMWARE_ELF}")
    add_dependencies(station_input_test telearm-avrsim telearm_firmware telearm_fw_leader)
  endif()
endif()
