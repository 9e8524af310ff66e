# Browser tests (label e2e): tests/e2e/run.mjs drives Debian's chromium through playwright-core
# against `telearm run --robot avrsim`, one station per case. Registered only when chromium and
# web/node_modules are there; not under the sanitizer preset (the latency budgets are for Release).
# RUN_SERIAL: measured, two of these side by side on 2 cores starve each other's simulators (the
# firmware in simavr runs in real time): links were lost and held jogs went stale.
find_program(TELEARM_NODE node)
if(TELEARM_NODE AND EXISTS /usr/bin/chromium AND EXISTS ${PROJECT_SOURCE_DIR}/web/node_modules AND TARGET telearm
   AND TARGET telearm_web AND NOT TELEARM_SANITIZE)
  add_test(NAME e2e_browser COMMAND ${TELEARM_NODE} tests/e2e/run.mjs WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(e2e_browser PROPERTIES
    LABELS e2e
    TIMEOUT 420
    RUN_SERIAL TRUE
    ENVIRONMENT "TELEARM_EXE=$<TARGET_FILE:telearm>;TELEARM_E2E_ARTIFACTS=${CMAKE_BINARY_DIR}/e2e-artifacts;TELEARM_WEB_DIR=${PROJECT_SOURCE_DIR}/web/dist")
  # Operator inputs on the page (tests/e2e/input.mjs): the phone layout and touch jog, the phone's
  # orientation through the station's phone source, the gamepad, the Input panel (with the
  # simulated serial IMU of tests/tools/imu_sim as a device source).
  add_test(NAME e2e_input COMMAND ${TELEARM_NODE} tests/e2e/input.mjs WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set(TELEARM_E2E_INPUT_ENV "TELEARM_EXE=$<TARGET_FILE:telearm>;TELEARM_E2E_ARTIFACTS=${CMAKE_BINARY_DIR}/e2e-artifacts;TELEARM_WEB_DIR=${PROJECT_SOURCE_DIR}/web/dist")
  if(TARGET telearm-imu-sim)
    list(APPEND TELEARM_E2E_INPUT_ENV "TELEARM_IMU_SIM=$<TARGET_FILE:telearm-imu-sim>")
  endif()
  set_tests_properties(e2e_input PROPERTIES
    LABELS e2e
    TIMEOUT 420
    RUN_SERIAL TRUE
    ENVIRONMENT "${TELEARM_E2E_INPUT_ENV}")
  # Remote operation (tests/e2e/remote.mjs): HTTPS/WSS, and the page through telearm-netem.
  if(TARGET telearm-netem)
    add_test(NAME e2e_remote COMMAND ${TELEARM_NODE} tests/e2e/remote.mjs WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
    set_tests_properties(e2e_remote PROPERTIES
      LABELS e2e
      TIMEOUT 420
      RUN_SERIAL TRUE
      ENVIRONMENT "TELEARM_EXE=$<TARGET_FILE:telearm>;TELEARM_NETEM=$<TARGET_FILE:telearm-netem>;TELEARM_E2E_ARTIFACTS=${CMAKE_BINARY_DIR}/e2e-artifacts;TELEARM_WEB_DIR=${PROJECT_SOURCE_DIR}/web/dist")
  endif()
else()
  message(STATUS "telearm: e2e browser tests not registered (need node, /usr/bin/chromium, web/node_modules, the telearm_web target, no sanitizers)")
endif()
