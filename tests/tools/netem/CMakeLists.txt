# tests/tools/netem: an impaired-network TCP proxy for tests (docs/netem.md): the library
# telearm_netem, so C++ suites run it in-process, and the program telearm-netem, so browser
# tests and scripts run it as a child process. Not installed: a test tool, not part of the station.
add_library(telearm_netem STATIC netem_proxy.cpp)
target_include_directories(telearm_netem PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(telearm_netem PUBLIC Threads::Threads PRIVATE Boost::boost Boost::system nlohmann_json::nlohmann_json)
telearm_warnings(telearm_netem)
telearm_sanitized_glue(telearm_netem)

add_executable(telearm-netem main.cpp)
target_link_libraries(telearm-netem PRIVATE telearm_netem CLI11::CLI11)
telearm_warnings(telearm-netem)
telearm_sanitized_glue(telearm-netem)
