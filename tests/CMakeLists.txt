# Test suites, labelled for ctest -L: unit, cli, integration (real firmware in simavr), fuzz,
# e2e (the browser UI in headless chromium against telearm run), security (attacks and device
# faults replayed against telearm run), netem (the impaired-network proxy of tests/tools/netem).
# One precompiled header for every telearm_test binary (cmake/TelearmTargets.cmake): GoogleTest,
# nlohmann-json and the standard headers the suites share are parsed once per preset instead of
# once per test file. Only headers found on the default include path, so a test whose flags keep
# the compiler from using it still builds (from the headers themselves).
add_library(telearm_test_pch OBJECT support/test_pch_anchor.cpp)
target_link_libraries(telearm_test_pch PRIVATE GTest::gtest)
telearm_warnings(telearm_test_pch)
telearm_test_optimization(telearm_test_pch)
target_precompile_headers(telearm_test_pch PRIVATE <gtest/gtest.h> <nlohmann/json.hpp> <algorithm> <array> <chrono> <cmath>
                          <cstdint> <filesystem> <fstream> <functional> <map> <memory> <optional> <random> <sstream>
                          <string> <string_view> <thread> <vector>)
add_subdirectory(tools/netem)
add_subdirectory(tools/imu_sim)
add_subdirectory(unit/api)
add_subdirectory(unit/kinematics)
add_subdirectory(unit/motion)
add_subdirectory(unit/planning)
add_subdirectory(unit/station)
add_subdirectory(unit/link)
add_subdirectory(unit/bus)
add_subdirectory(unit/input)
add_subdirectory(unit/server)
add_subdirectory(unit/camera)
add_subdirectory(unit/firmware)
add_subdirectory(unit/avrsim)
add_subdirectory(unit/netem)
add_subdirectory(cli)
add_subdirectory(integration)
add_subdirectory(security)
add_subdirectory(fuzz)
add_subdirectory(e2e)
