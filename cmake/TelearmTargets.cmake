# Per-target build settings for telearm's own code (never global flags, never file(GLOB)).

# telearm_warnings(target): the project's warning set, errors unless TELEARM_WERROR=OFF.
function(telearm_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
                                           -Wold-style-cast -Wcast-align -Woverloaded-virtual)
  if(TELEARM_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

# telearm_test_optimization(target): a suite's own sources need no heavy optimisation — the code
# under test lives in the libraries, built with the tree's flags (-O3 in Release; -O1 under the
# sanitizers, which their reports need). Measured on station_test.cpp: GCC -O3 22 s, -O1 15.7 s;
# clang with ASan+UBSan -O1 31 s, -O0 13.5 s. The fuzzers are not suites: they keep -O1.
function(telearm_test_optimization target)
  if(TELEARM_SANITIZE)
    target_compile_options(${target} PRIVATE -O0)
  else()
    target_compile_options(${target} PRIVATE $<$<CONFIG:Release>:-O1>)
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
  gtest_discover_tests(${name} PROPERTIES LABELS "${T_LABELS}" DISCOVERY_TIMEOUT 60)
endfunction()
