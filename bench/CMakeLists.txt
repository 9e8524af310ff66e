# bench/: one Google Benchmark binary for every hot path (protocol codec here; kinematics
# sources are added beside it). Run with --benchmark_format=json.
find_package(benchmark REQUIRED)
add_executable(telearm_bench bench_protocol.cpp)
target_link_libraries(telearm_bench PRIVATE telearm_protocol benchmark::benchmark
                                            benchmark::benchmark_main)
telearm_warnings(telearm_bench)
