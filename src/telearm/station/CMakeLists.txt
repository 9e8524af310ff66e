# station/: calibration and the recorder now; the Station core (modes, state, backends) follows.
find_package(SQLite3 REQUIRED)
add_library(telearm_station calibration.cpp recorder.cpp)
target_include_directories(telearm_station PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_station PUBLIC telearm_model nlohmann_json::nlohmann_json SQLite::SQLite3 Threads::Threads PRIVATE fmt::fmt)
telearm_warnings(telearm_station)
