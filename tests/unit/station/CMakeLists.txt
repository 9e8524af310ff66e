# Station unit tests (label: unit).
telearm_test(telearm_station_tests LABELS unit SOURCES calibration_test.cpp recorder_test.cpp scene_test.cpp LIBS telearm_station telearm_kinematics)
