# tests/integration: telearm-avrsim driven as a subprocess; real firmware in simavr (label
# integration). Needs avr-gcc for the known-answer fixture firmware; skipped without it.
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
