# Planning unit tests (label: unit); the seeded random-scene sweep is the slow one (label: planning).
telearm_test(telearm_planning_tests LABELS unit SOURCES collision_test.cpp planner_test.cpp LIBS telearm_planning fcl)
telearm_test(telearm_planning_scene_tests LABELS planning SOURCES random_scenes_test.cpp LIBS telearm_planning)
