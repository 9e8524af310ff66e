# firmware/: the portable core (built for the host: unit tests, fuzzing) and the ATmega328P
# cross-build. The AVR build is a custom command running avr-g++ directly, so the rest of the
# project keeps the host toolchain.

# Host side: core (templated on the HAL) + host HAL. Header-only.
add_library(telearm_firmware_host INTERFACE)
target_include_directories(telearm_firmware_host INTERFACE ${PROJECT_SOURCE_DIR})
target_link_libraries(telearm_firmware_host INTERFACE telearm_protocol)

# Every file the AVR image depends on (explicit: no file(GLOB)).
set(TELEARM_FW_SOURCES
  ${CMAKE_CURRENT_SOURCE_DIR}/main_avr.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/hal/avr/avr_hal.cpp)
set(TELEARM_FW_HEADERS
  ${CMAKE_CURRENT_SOURCE_DIR}/hal/avr/avr_hal.hpp
  ${CMAKE_CURRENT_SOURCE_DIR}/core/config_store.hpp
  ${CMAKE_CURRENT_SOURCE_DIR}/core/controller.hpp
  ${CMAKE_CURRENT_SOURCE_DIR}/core/firmware_info.hpp
  ${CMAKE_CURRENT_SOURCE_DIR}/core/hal.hpp
  ${CMAKE_CURRENT_SOURCE_DIR}/core/rate_limiter.hpp
  ${PROJECT_SOURCE_DIR}/src/telearm/link/protocol/crc32c.hpp
  ${PROJECT_SOURCE_DIR}/src/telearm/link/protocol/frame.hpp
  ${PROJECT_SOURCE_DIR}/src/telearm/link/protocol/frame_parser.hpp
  ${PROJECT_SOURCE_DIR}/src/telearm/link/protocol/messages.hpp
  ${PROJECT_SOURCE_DIR}/src/telearm/link/protocol/protocol.hpp
  ${PROJECT_SOURCE_DIR}/src/telearm/link/protocol/protocol_names.hpp
  ${PROJECT_SOURCE_DIR}/src/telearm/link/protocol/protocol_v1.hpp)

# Budgets with margin below the ATmega328P's 32 KB flash (minus a 0.5 KB Optiboot bootloader)
# and 2 KB RAM (the rest is stack).
set(TELEARM_FW_FLASH_LIMIT 28672 CACHE STRING "Fail the build above this many bytes of flash")
set(TELEARM_FW_RAM_LIMIT 1536 CACHE STRING "Fail the build above this many bytes of static RAM")

set(TELEARM_FIRMWARE_ELF "" CACHE INTERNAL "Path of the ATmega328P firmware ELF (empty: not built)")
set(TELEARM_LEADER_FIRMWARE_ELF "" CACHE INTERNAL "Path of the leader firmware ELF (empty: not built)")
if(TELEARM_BUILD_FIRMWARE)
  find_program(TELEARM_AVR_GXX avr-g++)
  find_program(TELEARM_AVR_OBJCOPY avr-objcopy)
  find_program(TELEARM_AVR_SIZE avr-size)
  if(TELEARM_AVR_GXX AND TELEARM_AVR_OBJCOPY AND TELEARM_AVR_SIZE)
    set(fw_dir ${CMAKE_BINARY_DIR}/firmware)
    set(fw_flags
      -mmcu=atmega328p -DF_CPU=16000000UL -Os -g -std=c++14
      -fno-exceptions -fno-rtti -fno-threadsafe-statics -ffunction-sections -fdata-sections
      -Wall -Wextra -Wpedantic -Wshadow -Wold-style-cast -Werror
      -I${PROJECT_SOURCE_DIR} -I${PROJECT_SOURCE_DIR}/src)
    # One image: <name>.elf/.hex/.map/.size.txt in build/firmware, built by target `target`, from
    # the same sources with extra compile definitions, each with its own size check.
    function(telearm_avr_image name target)
      set(elf ${fw_dir}/${name}.elf)
      set(hex ${fw_dir}/${name}.hex)
      set(size ${fw_dir}/${name}.size.txt)
      add_custom_command(
        OUTPUT ${elf}
        COMMAND ${CMAKE_COMMAND} -E make_directory ${fw_dir}
        COMMAND ${TELEARM_AVR_GXX} ${fw_flags} ${ARGN} ${TELEARM_FW_SOURCES}
                -Wl,--gc-sections -Wl,-Map=${fw_dir}/${name}.map -o ${elf}
        DEPENDS ${TELEARM_FW_SOURCES} ${TELEARM_FW_HEADERS}
        COMMENT "avr-g++: firmware/${name}.elf (ATmega328P, 16 MHz)"
        VERBATIM)
      add_custom_command(
        OUTPUT ${hex}
        COMMAND ${TELEARM_AVR_OBJCOPY} -O ihex -R .eeprom ${elf} ${hex}
        DEPENDS ${elf}
        COMMENT "avr-objcopy: firmware/${name}.hex"
        VERBATIM)
      add_custom_command(
        OUTPUT ${size}
        COMMAND ${CMAKE_COMMAND} -DAVR_SIZE=${TELEARM_AVR_SIZE} -DELF=${elf} -DREPORT=${size} -DNAME=${name}
                -DFLASH_LIMIT=${TELEARM_FW_FLASH_LIMIT} -DRAM_LIMIT=${TELEARM_FW_RAM_LIMIT}
                -P ${CMAKE_CURRENT_SOURCE_DIR}/check_avr_size.cmake
        DEPENDS ${elf} ${CMAKE_CURRENT_SOURCE_DIR}/check_avr_size.cmake
        COMMENT "avr-size: checking ${name} flash <= ${TELEARM_FW_FLASH_LIMIT} B, RAM <= ${TELEARM_FW_RAM_LIMIT} B"
        VERBATIM)
      add_custom_target(${target} ALL DEPENDS ${elf} ${hex} ${size})
    endfunction()
    set(fw_elf ${fw_dir}/telearm_fw.elf)
    set(fw_hex ${fw_dir}/telearm_fw.hex)
    telearm_avr_image(telearm_fw telearm_firmware)
    # The potentiometer leader arm (docs/input-pot-leader.md): reads A0..A5, streams
    # LEADER_SAMPLE, drives no servo, names itself "telearm-leader".
    set(leader_elf ${fw_dir}/telearm_fw_leader.elf)
    telearm_avr_image(telearm_fw_leader telearm_fw_leader -DTELEARM_FW_LEADER=1)
    set(TELEARM_LEADER_FIRMWARE_ELF ${leader_elf} CACHE INTERNAL "Path of the leader firmware ELF (empty: not built)")
    set(TELEARM_FIRMWARE_ELF ${fw_elf} CACHE INTERNAL "Path of the ATmega328P firmware ELF (empty: not built)")
    set_property(GLOBAL PROPERTY TELEARM_FIRMWARE_ELF ${fw_elf})
    # The simulator runs the ELF; telearm flash writes the HEX (cmake/TelearmInstall.cmake).
    install(FILES ${fw_elf} ${fw_hex} ${leader_elf} ${fw_dir}/telearm_fw_leader.hex DESTINATION ${CMAKE_INSTALL_DATADIR}/telearm/firmware)
  else()
    message(WARNING "TELEARM_BUILD_FIRMWARE is ON but avr-g++/avr-objcopy/avr-size were not found "
                    "(install gcc-avr binutils-avr avr-libc); the firmware image is not built.")
  endif()
endif()
