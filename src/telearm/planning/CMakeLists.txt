# planning/: collision geometry (FCL, meshes through assimp), the collision checker and joint-space
# motion planning (OMPL) for issue 15. docs/planning.md.
# omplConfig.cmake lists Boost's serialization and filesystem .so links next to libompl, but
# libompl-dev does not pull their -dev packages (no unversioned .so); libompl.so records the
# versioned ones it needs itself, so link it alone.
list(GET OMPL_LIBRARIES 0 telearm_ompl_library)
add_library(telearm_planning obstacles.cpp collision_model.cpp collision_checker.cpp live_geometry.cpp planner.cpp)
target_include_directories(telearm_planning PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_include_directories(telearm_planning SYSTEM PRIVATE ${OMPL_INCLUDE_DIR})
target_link_libraries(telearm_planning PUBLIC telearm_motion telearm_kinematics Eigen3::Eigen
                                       PRIVATE fcl assimp::assimp ${telearm_ompl_library} fmt::fmt)
telearm_warnings(telearm_planning)
# Under the sanitizers, the two files whose FCL templates (BVH construction over the SO-101's
# 320k triangles, the distance traversals) run in every mesh-loading test are built at -O2 and
# without UBSan's checks (ASan's stay): UBSan's checks keep Eigen's fixed-size expressions inside
# FCL from being inlined, and loading the SO-101's meshes took 16 s a test at -O1 and 12 s at -O2
# with them, 4.1 s without (CollisionModel.So101LoadsItsStlMeshes). live_geometry.cpp likewise:
# covering the SO-101's meshes with 72k spheres took that test from 4.1 to 16.2 s at -O1 with
# UBSan. The rest of planning/ and every caller keep both sanitizers.
if(TELEARM_SANITIZE)
  set_source_files_properties(collision_model.cpp collision_checker.cpp live_geometry.cpp PROPERTIES COMPILE_OPTIONS "-O2;-fno-sanitize=undefined")
endif()
