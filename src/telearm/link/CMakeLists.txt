# link/: the protocol codec (header-only, shared with the firmware), transports, the protocol v1
# session, the legacy thesis-protocol backend, and the launcher of the simulated arm.
add_library(telearm_protocol INTERFACE)
target_include_directories(telearm_protocol INTERFACE ${PROJECT_SOURCE_DIR}/src)

add_library(telearm_link STATIC
  fd_transport.cpp
  serial_transport.cpp
  session.cpp
  legacy_thesis_link.cpp
  simulated_arm.cpp)
target_link_libraries(telearm_link PUBLIC telearm_protocol Threads::Threads PRIVATE Boost::boost)
# find_avrsim_exe / find_bussim_exe / find_firmware_elf fall back to this build tree's paths (maybe not built yet).
target_compile_definitions(telearm_link PRIVATE
  TELEARM_AVRSIM_EXE_DEFAULT="${CMAKE_BINARY_DIR}/apps/telearm-avrsim/telearm-avrsim"
  TELEARM_BUSSIM_EXE_DEFAULT="${CMAKE_BINARY_DIR}/apps/telearm-bussim/telearm-bussim"
  TELEARM_FIRMWARE_ELF_DEFAULT="${CMAKE_BINARY_DIR}/firmware/telearm_fw.elf")
telearm_warnings(telearm_link)
