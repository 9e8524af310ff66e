# The browser UI: `npm run build` (tsc type check + Vite) → web/dist, rebuilt when a source
# changes. Added from the top-level CMakeLists.txt only when npm and web/node_modules exist
# (scripts/bootstrap runs `npm ci` here). `telearm run` serves web/dist.
# Every source under src/ (CONFIGURE_DEPENDS: a new file re-runs the glob at build time).
file(GLOB TELEARM_WEB_SRC CONFIGURE_DEPENDS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} src/*.ts src/*.css)
set(TELEARM_WEB_SOURCES index.html package.json package-lock.json tsconfig.json vite.config.ts ${TELEARM_WEB_SRC})
list(TRANSFORM TELEARM_WEB_SOURCES PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
set(TELEARM_WEB_STAMP ${CMAKE_CURRENT_BINARY_DIR}/telearm_web.stamp)
add_custom_command(
  OUTPUT ${TELEARM_WEB_STAMP}
  COMMAND ${TELEARM_NPM} run build --silent
  COMMAND ${CMAKE_COMMAND} -E touch ${TELEARM_WEB_STAMP}
  WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
  DEPENDS ${TELEARM_WEB_SOURCES}
  COMMENT "Building the web UI (npm run build -> web/dist)"
  VERBATIM)
add_custom_target(telearm_web ALL DEPENDS ${TELEARM_WEB_STAMP})
# The built UI under share/telearm/web (cmake/TelearmInstall.cmake).
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/dist/ DESTINATION ${CMAKE_INSTALL_DATADIR}/telearm/web)
