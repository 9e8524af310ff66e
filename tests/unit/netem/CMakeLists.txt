# tests/unit/netem: the netem proxy (tests/tools/netem) over real loopback sockets, against an
# echo server, a sink and a tiny Beast WebSocket server of the suite's own; the CLI cases run
# telearm-netem as a child process. Label: netem (its cases wait out real delays and stalls).
telearm_test(telearm_netem_tests LABELS netem
  SOURCES netem_proxy_test.cpp
  LIBS telearm_netem Boost::boost Boost::system nlohmann_json::nlohmann_json)
target_compile_definitions(telearm_netem_tests PRIVATE TELEARM_NETEM_EXE="$<TARGET_FILE:telearm-netem>")
add_dependencies(telearm_netem_tests telearm-netem)
