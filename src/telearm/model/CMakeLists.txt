# model/: RobotModel (const after construction), built-in arms, model files.
add_library(telearm_model robot_model.cpp builtin_models.cpp model_file.cpp)
target_include_directories(telearm_model PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_model PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json PRIVATE fmt::fmt)
telearm_warnings(telearm_model)
