# input/: operator input devices outside the browser (issue 17; input_device.hpp is the seam).
# One library a device, so each helper's block stays separate.

# ---- potentiometer leader arm (pot_leader.*; docs/input-pot-leader.md) -------------------------
add_library(telearm_input_pot_leader STATIC pot_leader.cpp)
target_include_directories(telearm_input_pot_leader PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_input_pot_leader PUBLIC telearm_link telearm_protocol Eigen3::Eigen
                      PRIVATE nlohmann_json::nlohmann_json)
# find_leader_firmware_elf falls back to this build tree's image (maybe not built yet).
target_compile_definitions(telearm_input_pot_leader PRIVATE
  TELEARM_LEADER_FIRMWARE_ELF_DEFAULT="${CMAKE_BINARY_DIR}/firmware/telearm_fw_leader.elf")
telearm_warnings(telearm_input_pot_leader)
telearm_sanitized_glue(telearm_input_pot_leader)
