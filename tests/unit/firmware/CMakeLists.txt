# tests/unit/firmware: the firmware core on the host HAL (state machine, limits, rate limiting,
# watchdog, e-stop, EEPROM, telemetry). Label: unit.
telearm_test(telearm_firmware_tests LABELS unit
  SOURCES test_rate_limiter.cpp test_config_store.cpp test_controller.cpp test_controller_model.cpp test_corrupted_link.cpp
  LIBS telearm_firmware_host)
target_include_directories(telearm_firmware_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
