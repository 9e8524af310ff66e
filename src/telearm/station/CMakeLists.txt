# station/: calibration now; the Station core (modes, state, backends, recorder) follows.
add_library(telearm_station calibration.cpp)
target_include_directories(telearm_station PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_station PUBLIC telearm_model nlohmann_json::nlohmann_json PRIVATE fmt::fmt)
telearm_warnings(telearm_station)
