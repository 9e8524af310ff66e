# One Google Benchmark binary for every hot path; peers (Orocos KDL) are built on the identical
# chain in the same binary so that ratios come from one run. Names: <what>/<who>, e.g. fk/telearm,
# fk/kdl. bench_kinematics.cpp provides main(). Run with --benchmark_format=json.
find_package(benchmark REQUIRED)
find_package(orocos_kdl REQUIRED)
add_executable(telearm_bench bench_kinematics.cpp bench_protocol.cpp bench_teleop.cpp bench_ik_numeric.cpp bench_link.cpp bench_station.cpp bench_server.cpp bench_estop.cpp bench_bus.cpp bench_planning.cpp bench_remote.cpp bench_input.cpp)
target_include_directories(telearm_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests/support ${PROJECT_SOURCE_DIR}/tests/unit/server ${orocos_kdl_INCLUDE_DIRS})
target_link_libraries(telearm_bench PRIVATE telearm_kinematics telearm_motion telearm_planning telearm_station telearm_backends telearm_protocol telearm_link telearm_bus telearm_server telearm_input_pot_leader Boost::boost Boost::system OpenSSL::SSL OpenSSL::Crypto
                                            ${orocos_kdl_LIBRARIES} benchmark::benchmark fmt::fmt)
telearm_warnings(telearm_bench)
# link/ack_rate_avrsim runs the built firmware in the built simulator (skipped if either is missing).
target_compile_definitions(telearm_bench PRIVATE
  TELEARM_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data"
  TELEARM_AVRSIM_EXE="${CMAKE_BINARY_DIR}/apps/telearm-avrsim/telearm-avrsim"
  TELEARM_FIRMWARE_ELF="${TELEARM_FIRMWARE_ELF}")
# camera/*: capture cost per frame (bench_camera.cpp), when telearm_camera is built (FFmpeg found).
if(TARGET telearm_camera)
  find_program(TELEARM_FFMPEG_EXE ffmpeg)
  target_sources(telearm_bench PRIVATE bench_camera.cpp)
  target_include_directories(telearm_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/camera)
  target_link_libraries(telearm_bench PRIVATE telearm_camera PkgConfig::TELEARM_FFMPEG)
  target_compile_definitions(telearm_bench PRIVATE TELEARM_FFMPEG_EXE="${TELEARM_FFMPEG_EXE}")
endif()
