# tests/unit/link: protocol v1 codec (CRC, frame parser, typed messages). Label: unit.
telearm_test(telearm_protocol_tests LABELS unit
  SOURCES test_crc32c.cpp test_messages.cpp test_frame_parser.cpp
  LIBS telearm_protocol)
target_include_directories(telearm_protocol_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
