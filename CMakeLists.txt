# telearm: supervisory teleoperation station for low-cost serial robot arms.
cmake_minimum_required(VERSION 3.25)
project(telearm VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(TELEARM_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(TELEARM_WERROR "Treat warnings as errors on project targets" ON)
option(TELEARM_BUILD_FIRMWARE "Cross-compile the ATmega328P firmware with avr-gcc" ON)
option(TELEARM_UNITY "Unity-build the header-heavy libraries and programs (cmake/TelearmTargets.cmake)" ON)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(TelearmTargets)
# bin/, share/telearm, share/doc/telearm (cmake/TelearmInstall.cmake; apps/telearm/resources.hpp)
include(GNUInstallDirs)

if(TELEARM_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)
find_package(Threads REQUIRED)
find_package(Boost 1.74 REQUIRED COMPONENTS system)
find_package(OpenSSL REQUIRED)  # the server's TLS (src/telearm/server/tls.cpp, Beast over Asio's SSL)
# Collision geometry and motion planning (src/telearm/planning): FCL, OMPL, assimp for meshes.
find_package(fcl 0.7 REQUIRED)
find_package(ompl 1.5 REQUIRED)
find_package(assimp 5.2 REQUIRED)

# The suites and the benchmarks need the packages in deps/debian-test.txt (GoogleTest, Google
# Benchmark, Orocos KDL as test oracle and benchmark peer). Each defaults to ON only when its
# packages are installed, so the station (make run) configures with deps/debian.txt alone;
# make test turns both ON, which makes a missing package a configure error.
find_package(GTest QUIET)
find_package(benchmark QUIET)
find_package(orocos_kdl QUIET)
set(telearm_tests_default OFF)
if(GTest_FOUND AND orocos_kdl_FOUND)
  set(telearm_tests_default ON)
endif()
set(telearm_bench_default OFF)
if(benchmark_FOUND AND orocos_kdl_FOUND)
  set(telearm_bench_default ON)
endif()
option(TELEARM_BUILD_TESTS "Build the test suites (GoogleTest, KDL: deps/debian-test.txt)" ${telearm_tests_default})
option(TELEARM_BUILD_BENCH "Build the Google Benchmark binary (benchmark, KDL: deps/debian-test.txt)" ${telearm_bench_default})
if(TELEARM_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()

add_subdirectory(src/telearm)
# firmware/ always builds its portable core for the host (unit tests, fuzzing); the AVR
# cross-build inside it is guarded by TELEARM_BUILD_FIRMWARE and avr-gcc being present.
add_subdirectory(firmware)
add_subdirectory(apps)
# The browser UI (web/, npm + Vite), when its npm packages are installed (scripts/bootstrap).
find_program(TELEARM_NPM npm)
if(TELEARM_NPM AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/web/node_modules)
  add_subdirectory(web)
else()
  message(STATUS "telearm: web UI not built (needs npm and web/node_modules: run scripts/bootstrap)")
endif()
if(TELEARM_BUILD_TESTS)
  add_subdirectory(tests)
else()
  message(STATUS "telearm: test suites not built (TELEARM_BUILD_TESTS=OFF; scripts/bootstrap test installs what they need)")
endif()
if(TELEARM_BUILD_BENCH)
  add_subdirectory(bench)
else()
  message(STATUS "telearm: benchmarks not built (TELEARM_BUILD_BENCH=OFF; scripts/bootstrap test installs what they need)")
endif()
# cmake --install and the .deb (make package): cmake/TelearmInstall.cmake.
include(TelearmInstall)
