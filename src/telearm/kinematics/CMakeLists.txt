# kinematics/: FK, Jacobian, orientation conventions, closed-form IK and the restricted workspace,
# numeric IK for any chain and the facade that picks between them.
add_library(telearm_kinematics
  rotation.cpp forward_kinematics.cpp jacobian.cpp thesis_closed_form.cpp ik_analytic.cpp ik_numeric.cpp ik_solver.cpp)
target_include_directories(telearm_kinematics PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_kinematics PUBLIC telearm_model Eigen3::Eigen PRIVATE fmt::fmt)
telearm_warnings(telearm_kinematics)
