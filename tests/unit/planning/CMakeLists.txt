# Planning unit tests (label: unit); the seeded random-scene sweep is the slow one (label: planning).
telearm_test(telearm_planning_tests LABELS unit SOURCES collision_test.cpp planner_test.cpp live_distance_test.cpp live_geometry_test.cpp LIBS telearm_planning fcl)
telearm_test(telearm_planning_scene_tests LABELS planning SOURCES random_scenes_test.cpp LIBS telearm_planning)
if(TELEARM_SANITIZE)
  # Budgets a planner must find a path within grow with the sanitizers' ~20x slower checks.
  target_compile_definitions(telearm_planning_tests PRIVATE TELEARM_PLANNING_SLOWDOWN=10)
endif()
# The live clearance query allocates nothing (counts every operator new, so its own binary).
telearm_test(telearm_live_no_allocation_tests LABELS unit SOURCES live_no_allocation_test.cpp ${PROJECT_SOURCE_DIR}/tests/support/allocation_counter.cpp
  LIBS telearm_planning)
target_include_directories(telearm_live_no_allocation_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_compile_definitions(telearm_live_no_allocation_tests PRIVATE TELEARM_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
