# The station's libraries, one folder a concern (see docs and ../../README.md for the map).
# model/ and kinematics/ live on other branches until merged; skip them when absent so each
# branch configures on its own.
foreach(dir model kinematics)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
add_subdirectory(link)
