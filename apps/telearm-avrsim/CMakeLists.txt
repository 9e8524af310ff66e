# apps/telearm-avrsim: the firmware ELF in simavr, USART0 on a pty, servo pulses as JSON lines.
find_package(PkgConfig REQUIRED)
pkg_check_modules(SIMAVR REQUIRED IMPORTED_TARGET simavr simavrparts)

# Pure logic (no simavr), unit-tested on its own: pulse measurement, servo response, pacing.
add_library(telearm_avrsim_core STATIC
  servo_pulse_meter.cpp
  servo_response_model.cpp
  wall_clock_pacer.cpp)
target_include_directories(telearm_avrsim_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
telearm_warnings(telearm_avrsim_core)
telearm_unity(telearm_avrsim_core)

add_executable(telearm-avrsim
  main.cpp
  adc_inputs.cpp
  eeprom_image.cpp
  json_line_writer.cpp
  pty_link.cpp
  simulated_mcu.cpp
  uart_pty_bridge.cpp
  servo_pin_monitor.cpp)
target_link_libraries(telearm-avrsim PRIVATE telearm_avrsim_core PkgConfig::SIMAVR
                      nlohmann_json::nlohmann_json CLI11::CLI11 util)
telearm_warnings(telearm-avrsim)
telearm_unity(telearm-avrsim)

# firmware/ sets TELEARM_FIRMWARE_ELF (empty when avr-gcc is missing or the cross-build is off);
# when it is set, that ELF is the default for --elf, otherwise --elf is required.
if(TELEARM_FIRMWARE_ELF)
  target_compile_definitions(telearm-avrsim PRIVATE TELEARM_AVRSIM_DEFAULT_ELF="${TELEARM_FIRMWARE_ELF}")
endif()
