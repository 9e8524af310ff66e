# The station's libraries, one folder a concern (see docs and ../../README.md for the map).
add_subdirectory(model)
add_subdirectory(kinematics)
add_subdirectory(link)
