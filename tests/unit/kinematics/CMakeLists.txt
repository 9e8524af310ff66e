# Kinematics unit tests (label: unit). KDL is the independent FK oracle; urdfdom parses the
# URDF test arms a second time for the tests' own FK product.
find_package(orocos_kdl REQUIRED)
find_package(urdfdom REQUIRED)
telearm_test(telearm_kinematics_tests LABELS unit
  SOURCES model_test.cpp forward_kinematics_test.cpp rotation_test.cpp jacobian_test.cpp ik_analytic_test.cpp
  LIBS telearm_kinematics ${orocos_kdl_LIBRARIES})
target_include_directories(telearm_kinematics_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
telearm_test(telearm_no_allocation_tests LABELS unit SOURCES no_allocation_test.cpp ${PROJECT_SOURCE_DIR}/tests/support/allocation_counter.cpp LIBS telearm_kinematics)
target_include_directories(telearm_no_allocation_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)

# URDF import/export and numeric IK over the arms in tests/data.
set(telearm_test_data_dir ${PROJECT_SOURCE_DIR}/tests/data)
telearm_test(telearm_urdf_tests LABELS unit SOURCES urdf_import_test.cpp
  LIBS telearm_kinematics ${orocos_kdl_LIBRARIES} ${urdfdom_LIBRARIES})
telearm_test(telearm_ik_numeric_tests LABELS unit SOURCES ik_numeric_test.cpp LIBS telearm_kinematics ${urdfdom_LIBRARIES})
telearm_test(telearm_ik_numeric_no_allocation_tests LABELS unit SOURCES ik_numeric_no_allocation_test.cpp ${PROJECT_SOURCE_DIR}/tests/support/allocation_counter.cpp
  LIBS telearm_kinematics ${urdfdom_LIBRARIES})
foreach(t telearm_urdf_tests telearm_ik_numeric_tests telearm_ik_numeric_no_allocation_tests)
  target_include_directories(${t} PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
  target_include_directories(${t} SYSTEM PRIVATE ${urdfdom_INCLUDE_DIRS})
  target_compile_definitions(${t} PRIVATE TELEARM_TEST_DATA_DIR="${telearm_test_data_dir}")
  if(TELEARM_SANITIZE)
    # The sanitizers slow the solver ~20x: fewer poses keep the suite near a minute.
    target_compile_definitions(${t} PRIVATE TELEARM_IK_POSES=1000)
  endif()
endforeach()
