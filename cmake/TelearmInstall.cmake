# cmake --install and the .deb (CPack). The layout, under any prefix (GNU dirs):
#   bin/telearm, bin/telearm-avrsim, bin/telearm-bussim
#   share/telearm/web       the built UI (web/CMakeLists.txt)
#   share/telearm/firmware  telearm_fw.elf (simulator), telearm_fw.hex (telearm flash) (firmware/CMakeLists.txt)
#   share/telearm/models    the built-in models and their meshes
#   share/doc/telearm       README.md and docs/
#   lib/udev/rules.d        60-telearm.rules (serial access, FTDI latency)
# The installed telearm finds share/telearm relative to itself (apps/telearm/resources.hpp).

install(TARGETS telearm telearm-avrsim telearm-bussim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/models/ DESTINATION ${CMAKE_INSTALL_DATADIR}/telearm/models)
install(FILES ${PROJECT_SOURCE_DIR}/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/docs)
# udev reads /usr/lib/udev/rules.d (and /etc/udev/rules.d), so the rule takes effect from the
# .deb (prefix /usr); under another prefix, copy it there by hand.
install(FILES ${PROJECT_SOURCE_DIR}/packaging/udev/60-telearm.rules DESTINATION lib/udev/rules.d)

# The .deb's Depends and Recommends: the packages deps/debian.txt marks deb:Depends /
# deb:Recommends, and dpkg-shlibdeps' run-time packages of the linked shared libraries (the
# -dev packages in deps/debian.txt are their build side).
file(STRINGS ${PROJECT_SOURCE_DIR}/deps/debian.txt telearm_deps_lines REGEX "^[a-z0-9][a-z0-9.+-]+[ \t]+deb:")
set(telearm_deb_depends "")
set(telearm_deb_recommends "")
foreach(line IN LISTS telearm_deps_lines)
  string(REGEX MATCH "^([a-z0-9][a-z0-9.+-]+)[ \t]+deb:([A-Za-z]+)" _ "${line}")
  if(CMAKE_MATCH_2 STREQUAL "Depends")
    list(APPEND telearm_deb_depends ${CMAKE_MATCH_1})
  elseif(CMAKE_MATCH_2 STREQUAL "Recommends")
    list(APPEND telearm_deb_recommends ${CMAKE_MATCH_1})
  else()
    message(FATAL_ERROR "deps/debian.txt: '${line}': expected deb:Depends or deb:Recommends, got deb:${CMAKE_MATCH_2}")
  endif()
endforeach()
list(JOIN telearm_deb_depends ", " telearm_deb_depends)
list(JOIN telearm_deb_recommends ", " telearm_deb_recommends)

set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME telearm)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_CONTACT "telearm maintainers <telearm@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "supervisory teleoperation station for low-cost serial robot arms")
# (one string: a ';' would split it into a CMake list)
set(CPACK_PACKAGE_DESCRIPTION "Drives a hobby-servo robot arm over a checked serial link from a browser UI, with exact
real-time kinematics. The default robot is the arm's real ATmega328P firmware running in simavr.
Includes telearm-avrsim, telearm-bussim, the firmware image and the built-in arm models.")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION electronics)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "${telearm_deb_depends}")
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "${telearm_deb_recommends}")
# gzip: a third of xz's packing time for a few MB more (the meshes are most of it)
set(CPACK_DEBIAN_COMPRESSION_TYPE gzip)
set(CPACK_STRIP_FILES ON)
include(CPack)
