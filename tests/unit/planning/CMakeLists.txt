# Planning unit tests (label: unit; the random-scene sweep also carries `planning`).
telearm_test(telearm_planning_tests LABELS unit SOURCES collision_test.cpp LIBS telearm_planning fcl)
