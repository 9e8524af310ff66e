# Test suites, labelled for ctest -L: unit, cli, integration (real firmware in simavr), fuzz,
# e2e (the browser UI in headless chromium against telearm run), security (attacks and device
# faults replayed against telearm run).
add_subdirectory(unit/api)
add_subdirectory(unit/kinematics)
add_subdirectory(unit/motion)
add_subdirectory(unit/planning)
add_subdirectory(unit/station)
add_subdirectory(unit/link)
add_subdirectory(unit/bus)
add_subdirectory(unit/server)
add_subdirectory(unit/camera)
add_subdirectory(unit/firmware)
add_subdirectory(unit/avrsim)
add_subdirectory(cli)
add_subdirectory(integration)
add_subdirectory(security)
add_subdirectory(fuzz)
add_subdirectory(e2e)
