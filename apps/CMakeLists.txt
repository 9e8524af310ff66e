# apps/telearm lives on another branch until merged; skipped when absent so this branch configures.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/telearm/CMakeLists.txt)
  add_subdirectory(telearm)
endif()
