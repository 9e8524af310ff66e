# tests/unit/link: protocol v1 codec (CRC, frame parser, typed messages) and the host Session against
# the real firmware core over a socketpair. Label: unit.
telearm_test(telearm_protocol_tests LABELS unit
  SOURCES test_crc32c.cpp test_messages.cpp test_frame_parser.cpp
  LIBS telearm_protocol)
target_include_directories(telearm_protocol_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)

# Session against the real firmware core (firmware/core on the host HAL) over a socketpair.
telearm_test(telearm_session_tests LABELS unit
  SOURCES session_test.cpp
  LIBS telearm_link telearm_firmware_host)

# station::SessionBackend (the RobotBackend over a Session) against the same firmware core: e-stop
# against a waiting command, hang-up seen in status().
telearm_test(telearm_session_backend_tests LABELS unit
  SOURCES session_backend_test.cpp
  LIBS telearm_backends telearm_firmware_host)
