# camera/: capture from a V4L2 camera, an MJPEG-over-HTTP stream or a lavfi test graph into a
# latest-only JPEG slot, through FFmpeg's libraries (docs/camera.md). Optional: without the
# FFmpeg development packages (deps/debian-test.txt) telearm_camera is simply not defined, so
# users test `if(TARGET telearm_camera)`; TELEARM_HAVE_CAMERA says the same to the whole tree.
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  # GLOBAL: the suites and the benchmark (other directories) link the FFmpeg target too.
  pkg_check_modules(TELEARM_FFMPEG QUIET IMPORTED_TARGET GLOBAL libavformat libavcodec libavdevice libavutil libswscale)
endif()
if(TELEARM_FFMPEG_FOUND)
  add_library(telearm_camera STATIC camera_source.cpp)
  target_include_directories(telearm_camera PUBLIC ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(telearm_camera PUBLIC Threads::Threads PRIVATE PkgConfig::TELEARM_FFMPEG fmt::fmt)
  telearm_warnings(telearm_camera)
  set(TELEARM_HAVE_CAMERA ON CACHE INTERNAL "telearm_camera is built (FFmpeg libraries found)")
else()
  set(TELEARM_HAVE_CAMERA OFF CACHE INTERNAL "telearm_camera is built (FFmpeg libraries found)")
  message(STATUS "telearm: camera capture not built (needs libavformat libavcodec libavdevice libavutil libswscale: deps/debian-test.txt)")
endif()
