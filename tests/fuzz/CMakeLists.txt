# tests/fuzz: libFuzzer targets (clang only, so the `asan` preset: ASan + UBSan + fuzzer).
# Each runs as a ctest labelled `fuzz` for a bounded time over a seed corpus of valid inputs
# that telearm_fuzz_seeds writes at test time (fixture fuzz_corpus); libFuzzer prints the
# execution count ("Done N runs", stat::number_of_executed_units) in the test log (ctest -V).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  return()
endif()

# A smoke run in make test (the 10^7-execution runs are make fuzz-long's): 10 s each finds a
# regression the seeds reach, and keeps the five of them under a minute of CI on two cores.
set(TELEARM_FUZZ_SECONDS 10 CACHE STRING "Seconds each fuzz ctest runs")

add_executable(telearm_fuzz_seeds fuzz_seed_corpus.cpp)
target_link_libraries(telearm_fuzz_seeds PRIVATE telearm_protocol)
target_include_directories(telearm_fuzz_seeds PRIVATE ${PROJECT_SOURCE_DIR}/tests)
telearm_warnings(telearm_fuzz_seeds)

set(corpus_root ${CMAKE_CURRENT_BINARY_DIR}/corpus)
add_test(NAME fuzz.seed_corpus COMMAND telearm_fuzz_seeds ${corpus_root})
set_tests_properties(fuzz.seed_corpus PROPERTIES LABELS fuzz FIXTURES_SETUP fuzz_corpus)

# telearm_fuzzer(name source corpus_subdir libs...)
function(telearm_fuzzer name source corpus)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE ${ARGN})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined
    -fsanitize-coverage-ignorelist=${CMAKE_CURRENT_SOURCE_DIR}/harness_coverage_ignorelist.txt)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  telearm_warnings(${name})
  # First directory: the working corpus libFuzzer grows; second: the pristine seeds.
  add_test(NAME fuzz.${corpus}
           COMMAND ${name} -max_total_time=${TELEARM_FUZZ_SECONDS} -timeout=10 -print_final_stats=1
                   ${corpus_root}/work/${corpus} ${corpus_root}/seeds/${corpus})
  set_tests_properties(fuzz.${corpus} PROPERTIES
    LABELS fuzz
    FIXTURES_REQUIRED fuzz_corpus
    TIMEOUT 180
    FAIL_REGULAR_EXPRESSION "ERROR: AddressSanitizer;ERROR: libFuzzer;runtime error:;INVARIANT")
endfunction()

telearm_fuzzer(telearm_fuzz_protocol fuzz_protocol_parser.cpp protocol telearm_protocol)
telearm_fuzzer(telearm_fuzz_firmware fuzz_firmware_core.cpp firmware telearm_firmware_host)
# The decoder's source is compiled into the fuzzer itself (the same file telearm_station builds),
# so libFuzzer's coverage instrumentation reaches it; a library would come uninstrumented.
telearm_fuzzer(telearm_fuzz_script fuzz_script_line.cpp script nlohmann_json::nlohmann_json fmt::fmt)
target_sources(telearm_fuzz_script PRIVATE ${PROJECT_SOURCE_DIR}/src/telearm/station/script_line.cpp)
target_include_directories(telearm_fuzz_script PRIVATE ${PROJECT_SOURCE_DIR}/src)
# The bus parsers' sources are compiled into the fuzzer for the same reason.
telearm_fuzzer(telearm_fuzz_bus fuzz_bus_status.cpp bus)
target_sources(telearm_fuzz_bus PRIVATE ${PROJECT_SOURCE_DIR}/src/telearm/bus/feetech.cpp
                                        ${PROJECT_SOURCE_DIR}/src/telearm/bus/dynamixel.cpp)
target_include_directories(telearm_fuzz_bus PRIVATE ${PROJECT_SOURCE_DIR}/src)
# The serial IMU line parser (docs/input-imu.md), compiled into the fuzzer for the same reason.
telearm_fuzzer(telearm_fuzz_imu fuzz_imu_line.cpp imu Eigen3::Eigen fmt::fmt)
target_sources(telearm_fuzz_imu PRIVATE ${PROJECT_SOURCE_DIR}/src/telearm/input/imu_lines.cpp)
target_include_directories(telearm_fuzz_imu PRIVATE ${PROJECT_SOURCE_DIR}/src)
