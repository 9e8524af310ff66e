# motion/: trajectories, virtual fixtures and object coupling for the teleoperation engine.
add_library(telearm_motion trajectory.cpp fixtures.cpp coupling.cpp)
target_include_directories(telearm_motion PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_motion PUBLIC telearm_kinematics Eigen3::Eigen PRIVATE fmt::fmt)
telearm_warnings(telearm_motion)
