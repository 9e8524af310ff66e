# model/: RobotModel (const after construction), built-in arms, model files, URDF import/export.
find_package(urdfdom REQUIRED)
add_library(telearm_model robot_model.cpp builtin_models.cpp model_file.cpp urdf_import.cpp urdf_export.cpp)
target_include_directories(telearm_model PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_model PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json PRIVATE fmt::fmt ${urdfdom_LIBRARIES})
target_include_directories(telearm_model SYSTEM PRIVATE ${urdfdom_INCLUDE_DIRS})
# The shipped URDF models (models/so101/...) are found in the source tree; $TELEARM_MODELS_DIR overrides.
target_compile_definitions(telearm_model PRIVATE TELEARM_MODELS_DIR_DEFAULT="${PROJECT_SOURCE_DIR}/models")
telearm_warnings(telearm_model)
telearm_unity(telearm_model)
telearm_sanitized_glue(telearm_model)
