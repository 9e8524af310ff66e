# tests/unit/avrsim: the simulator's pure logic (pulse measurement, servo response, pacing).
if(NOT TARGET telearm_avrsim_core)
  return()
endif()
telearm_test(avrsim_core_test
  LABELS unit
  SOURCES servo_pulse_meter_test.cpp servo_response_model_test.cpp wall_clock_pacer_test.cpp
  LIBS telearm_avrsim_core)
