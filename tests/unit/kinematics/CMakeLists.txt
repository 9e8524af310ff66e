# Kinematics unit tests (label: unit). KDL is the independent FK oracle.
find_package(orocos_kdl REQUIRED)
telearm_test(telearm_kinematics_tests LABELS unit
  SOURCES model_test.cpp forward_kinematics_test.cpp rotation_test.cpp jacobian_test.cpp ik_analytic_test.cpp
  LIBS telearm_kinematics ${orocos_kdl_LIBRARIES})
target_include_directories(telearm_kinematics_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
telearm_test(telearm_no_allocation_tests LABELS unit SOURCES no_allocation_test.cpp LIBS telearm_kinematics)
