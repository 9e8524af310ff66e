# tests/unit/input: operator input devices (issue 17). One block a device.

# ---- potentiometer leader: calibration file, conversion (label unit) ---------------------------
telearm_test(telearm_pot_leader_tests LABELS unit
  SOURCES pot_leader_calibration_test.cpp
  LIBS telearm_input_pot_leader)
