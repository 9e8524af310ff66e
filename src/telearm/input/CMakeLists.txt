# input/: operator input devices outside the browser (issue 17; docs/input.md) and the clutch
# and scaling that turn their samples into the servo's inputs.
add_library(telearm_input clutch.cpp)
target_include_directories(telearm_input PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_input PUBLIC telearm_kinematics Eigen3::Eigen)
telearm_warnings(telearm_input)
