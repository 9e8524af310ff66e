# Motion unit tests (label: unit).
telearm_test(telearm_motion_tests LABELS unit SOURCES trajectory_test.cpp fixtures_test.cpp LIBS telearm_motion)
