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

# ---- the bus-servo leader (bus_leader.hpp) ----
# Unit: the calibration's tick -> rad / gripper maps against LeRobot's formulas and the
# follower's own map and parser (telearm_station). Integration: the leader against the bus
# emulator on a real pty, both protocols, and against telearm-bussim's control pty.
telearm_test(telearm_bus_leader_unit_tests LABELS unit
  SOURCES bus_leader_calibration_test.cpp
  LIBS telearm_input_bus telearm_station telearm_kinematics)
if(TARGET telearm-bussim)
  telearm_test(telearm_bus_leader_tests LABELS integration
    SOURCES bus_leader_test.cpp
    LIBS telearm_input_bus telearm_bus telearm_link util)
  add_dependencies(telearm_bus_leader_tests telearm-bussim)
  target_include_directories(telearm_bus_leader_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
  target_compile_definitions(telearm_bus_leader_tests PRIVATE TELEARM_BUSSIM_EXE="$<TARGET_FILE:telearm-bussim>")
endif()

# ---- potentiometer leader: calibration file, conversion (label unit) ---------------------------
telearm_test(telearm_pot_leader_tests LABELS unit
  SOURCES pot_leader_calibration_test.cpp
  LIBS telearm_input_pot_leader)

# ---- the orientation devices' reference frames and the tilt mapping (clutch.hpp; label unit) ---
telearm_test(telearm_input_clutch_tests LABELS unit
  SOURCES orientation_clutch_test.cpp
  LIBS telearm_input telearm_input_imu)
