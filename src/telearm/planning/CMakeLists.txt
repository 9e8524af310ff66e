# planning/: collision geometry (FCL, meshes through assimp), the collision checker and joint-space
# motion planning (OMPL) for issue 15. docs/planning.md.
# omplConfig.cmake lists Boost's serialization and filesystem .so links next to libompl, but
# libompl-dev does not pull their -dev packages (no unversioned .so); libompl.so records the
# versioned ones it needs itself, so link it alone.
list(GET OMPL_LIBRARIES 0 telearm_ompl_library)
add_library(telearm_planning obstacles.cpp collision_model.cpp collision_checker.cpp planner.cpp)
target_include_directories(telearm_planning PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_include_directories(telearm_planning SYSTEM PRIVATE ${OMPL_INCLUDE_DIR})
target_link_libraries(telearm_planning PUBLIC telearm_motion telearm_kinematics Eigen3::Eigen
                                       PRIVATE fcl assimp::assimp ${telearm_ompl_library} fmt::fmt)
telearm_warnings(telearm_planning)
