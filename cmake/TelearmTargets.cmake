# Per-target build settings for telearm's own code (never global flags, never file(GLOB)).

# telearm_warnings(target): the project's warning set, errors unless TELEARM_WERROR=OFF.
function(telearm_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
                                           -Wold-style-cast -Wcast-align -Woverloaded-virtual)
  if(TELEARM_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

# telearm_test_optimization(target): a suite's own sources need no optimisation — the code under
# test lives in the libraries, built with the tree's flags. Measured on station_test.cpp: GCC -O3
# 22 s, -O1 10.6 s, -O0 8.5 s; clang with ASan+UBSan -O1 31 s, -O0 13.5 s. The fuzzers are not
# suites: they keep -O1.
function(telearm_test_optimization target)
  if(TELEARM_SANITIZE)
    target_compile_options(${target} PRIVATE -O0)
  else()
    target_compile_options(${target} PRIVATE $<$<CONFIG:Release>:-O0>)
  endif()
endfunction()

# telearm_sanitized_glue(target): under the sanitizers, code whose run time the tests never feel
# (message decoding, the HTTP/WebSocket server, model files, the station's command handling, the
# CLI) is compiled at -O0: its Beast, nlohmann-json and CLI11 templates cost a sanitizer build
# most of its time at -O1 (ws_session.cpp 54 s at -O1, 20 s at -O0; the CLI's
# station_commands.cpp 21 s and 9.5 s), and the sanitizers check -O0 code just as well. The
# kinematics, motion, bus, link and firmware code that control loops, fuzzers and property
# tests run hot keeps the tree's -O1. Release builds are untouched.
function(telearm_sanitized_glue target)
  if(TELEARM_SANITIZE)
    target_compile_options(${target} PRIVATE -O0)
  endif()
endfunction()

# telearm_test(name LABELS l1 [l2..] SOURCES s1 [s2..] LIBS lib1 [lib2..])
# A GoogleTest binary whose cases are registered with ctest one by one under the labels.
function(telearm_test name)
  cmake_parse_arguments(T "" "" "LABELS;SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main)
  telearm_warnings(${name})
  telearm_test_optimization(${name})
  if(TARGET telearm_test_pch)
    target_precompile_headers(${name} REUSE_FROM telearm_test_pch)
  endif()
  gtest_discover_tests(${name} PROPERTIES LABELS "${T_LABELS}" DISCOVERY_TIMEOUT 60)
endfunction()

# telearm_unity(target): the target's sources are compiled in batches of up to 8 (CMake's unity
# build), so the Beast, nlohmann-json, CLI11, spdlog and Eigen templates they share are parsed
# and instantiated once a batch instead of once a file (measured: make run's targets from clean,
# 550 CPU s one file a unit, 332 CPU s in batches). For the libraries and programs whose
# build time is mostly those headers; the hot kinematics and motion code, whose benchmarks are
# the project's measured figures, and the test suites stay one file a unit. TELEARM_UNITY=OFF
# turns it off (e.g. to check that every file still includes what it uses).
# The batches are balanced (10 sources: 5 + 5, not 8 + 2), so the two cores of a build finish
# a target's batches together.
function(telearm_unity target)
  if(TELEARM_UNITY)
    get_target_property(sources ${target} SOURCES)
    list(FILTER sources INCLUDE REGEX "\\.(cpp|cc|cxx)$")
    list(LENGTH sources n)
    math(EXPR batches "(${n} + 7) / 8")
    if(batches LESS 1)
      set(batches 1)
    endif()
    math(EXPR size "(${n} + ${batches} - 1) / ${batches}")
    if(size LESS 1)
      set(size 1)
    endif()
    set_target_properties(${target} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE ${size})
  endif()
endfunction()
