# input/: operator input devices behind the InputDevice seam (input_device.hpp; docs/input.md).

# ---- the bus-servo leader arm (bus_leader.hpp; docs/input-bus.md) ----
add_library(telearm_input_bus STATIC bus_leader.cpp)
target_include_directories(telearm_input_bus PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_input_bus PUBLIC telearm_bus telearm_link telearm_model nlohmann_json::nlohmann_json Threads::Threads)
telearm_warnings(telearm_input_bus)
