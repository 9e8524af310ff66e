# Motion unit tests (label: unit).
telearm_test(telearm_motion_tests LABELS unit SOURCES trajectory_test.cpp fixtures_test.cpp teleop_servo_test.cpp LIBS telearm_motion)
target_include_directories(telearm_motion_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
# The servo on URDF-derived arms (numeric IK), with the allocation counter for step().
telearm_test(telearm_motion_urdf_tests LABELS unit
  SOURCES teleop_servo_urdf_test.cpp ${PROJECT_SOURCE_DIR}/tests/support/allocation_counter.cpp LIBS telearm_motion)
target_include_directories(telearm_motion_urdf_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_compile_definitions(telearm_motion_urdf_tests PRIVATE TELEARM_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
