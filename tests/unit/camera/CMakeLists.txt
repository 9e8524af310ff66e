# tests/unit/camera: CameraSource against real FFmpeg sources — lavfi test graphs in-process and an
# `ffmpeg -f mpjpeg -listen 1` child serving MJPEG over HTTP on loopback. Label: camera.
if(TARGET telearm_camera)
  find_program(TELEARM_FFMPEG_EXE ffmpeg)
  telearm_test(telearm_camera_tests LABELS camera
    SOURCES camera_source_test.cpp
    LIBS telearm_camera PkgConfig::TELEARM_FFMPEG)
  target_compile_definitions(telearm_camera_tests PRIVATE TELEARM_FFMPEG_EXE="${TELEARM_FFMPEG_EXE}")
endif()
