# Station unit tests (label: unit).
telearm_test(telearm_station_tests LABELS unit SOURCES calibration_test.cpp input_hub_test.cpp lerobot_calibration_test.cpp recorder_test.cpp scene_test.cpp seqlock_test.cpp LIBS telearm_station telearm_kinematics)

# The RobotBackend contract against `sim` (the firmware core in-process). The same source runs
# against avrsim and legacy under label integration (tests/integration/CMakeLists.txt).
telearm_test(telearm_backend_contract_tests LABELS unit
  SOURCES robot_backend_contract.cpp ${PROJECT_SOURCE_DIR}/tests/support/allocation_counter.cpp
  LIBS telearm_backends)
target_include_directories(telearm_backend_contract_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_compile_definitions(telearm_backend_contract_tests PRIVATE TELEARM_CONTRACT_SIM=1)

# The Station against the sim backend (firmware core in-process, real protocol session).
telearm_test(telearm_station_core_tests LABELS unit SOURCES station_test.cpp station_estop_test.cpp station_api_contract_test.cpp station_loop_test.cpp LIBS telearm_station telearm_backends telearm_kinematics)
target_include_directories(telearm_station_core_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)

# The planning layer through the Station (issue 15): the planned mode, plan / execute, IK branches,
# the C-space slice, the clearance guard, checked against FCL alone.
telearm_test(telearm_station_planning_tests LABELS unit SOURCES station_planning_test.cpp LIBS telearm_station telearm_backends telearm_kinematics telearm_planning)

# URDF-derived arms: the generic calibration and the Station on `sim` with so101_class.urdf.
# The SO-101's jaw frame is checked against urdfdom's own product (tests/unit/kinematics/urdf_test_arms.hpp).
find_package(urdfdom REQUIRED)
telearm_test(telearm_station_urdf_tests LABELS unit SOURCES station_urdf_test.cpp LIBS telearm_station telearm_backends telearm_kinematics fmt::fmt ${urdfdom_LIBRARIES})
target_compile_definitions(telearm_station_urdf_tests PRIVATE TELEARM_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
target_include_directories(telearm_station_urdf_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/kinematics)
target_include_directories(telearm_station_urdf_tests SYSTEM PRIVATE ${urdfdom_INCLUDE_DIRS})

# `telearm script`: the line decoder (script_line.hpp; every bad line class, the reader's limit)
# and ScriptRunner on the sim backend.
telearm_test(telearm_script_line_tests LABELS unit SOURCES script_line_test.cpp script_runner_test.cpp LIBS telearm_station telearm_backends)

# The bus-servo backend (bus_backend.hpp): tick map and seam, and the backend against the
# in-process emulator on a pty pair (real bytes). Then the RobotBackend contract for `feetech`
# and `dynamixel` against telearm-bussim processes (label integration: child processes, ~20 s).
telearm_test(telearm_bus_backend_tests LABELS unit SOURCES bus_backend_test.cpp LIBS telearm_backends telearm_bus util)
target_include_directories(telearm_bus_backend_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
telearm_test(telearm_bus_backend_contract_tests LABELS integration
  SOURCES robot_backend_contract.cpp ${PROJECT_SOURCE_DIR}/tests/support/allocation_counter.cpp
  LIBS telearm_backends)
target_include_directories(telearm_bus_backend_contract_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
target_compile_definitions(telearm_bus_backend_contract_tests PRIVATE TELEARM_CONTRACT_BUS=1
  TELEARM_BUSSIM_EXE="$<TARGET_FILE:telearm-bussim>")
add_dependencies(telearm_bus_backend_contract_tests telearm-bussim)
