# kinematics/: FK, Jacobian, orientation conventions, closed-form IK and the restricted workspace.
add_library(telearm_kinematics
  rotation.cpp forward_kinematics.cpp jacobian.cpp thesis_closed_form.cpp ik_analytic.cpp)
target_include_directories(telearm_kinematics PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_kinematics PUBLIC telearm_model Eigen3::Eigen PRIVATE fmt::fmt)
telearm_warnings(telearm_kinematics)
