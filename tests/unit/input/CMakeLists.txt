# tests/unit/input: the operator input devices of issue 17 (docs/input.md).

# --- serial IMU (docs/input-imu.md): the line parser against the firmware's own conventions, a
# seeded round-trip property over both formats, and the real SerialImu against telearm-imu-sim
# (tests/tools/imu_sim) on a real pty. Label: unit. ---
telearm_test(telearm_input_imu_tests LABELS unit
  SOURCES imu_lines_test.cpp serial_imu_pty_test.cpp
  LIBS telearm_input_imu fmt::fmt)
target_include_directories(telearm_input_imu_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
add_dependencies(telearm_input_imu_tests telearm-imu-sim)
target_compile_definitions(telearm_input_imu_tests PRIVATE TELEARM_IMU_SIM_EXE="$<TARGET_FILE:telearm-imu-sim>")
# --- end serial IMU ---
