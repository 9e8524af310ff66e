# Test suites, labelled for ctest -L: unit, cli, integration (real firmware in simavr), fuzz.
add_subdirectory(unit/link)
add_subdirectory(unit/firmware)
add_subdirectory(unit/avrsim)
add_subdirectory(integration)
add_subdirectory(fuzz)
# Suites owned by other branches; skipped until they exist so each branch configures alone.
foreach(dir unit/kinematics cli)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
