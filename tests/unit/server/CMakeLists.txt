# tests/unit/server: WebServer over real loopback sockets with a Beast client and a fake
# StationApi (tests/support/fake_station_api.hpp). Label: unit.
telearm_test(telearm_server_tests LABELS unit
  SOURCES web_server_test.cpp
  LIBS telearm_server Boost::boost Boost::system)
target_include_directories(telearm_server_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
# The TLS identity (tls.cpp) and HTTPS / WSS with Beast's SSL client.
telearm_test(telearm_tls_tests LABELS unit
  SOURCES tls_test.cpp
  LIBS telearm_server Boost::boost Boost::system OpenSSL::SSL OpenSSL::Crypto)
target_include_directories(telearm_tls_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
# The link clock (input_clock.cpp) on simulated links, and the server's pings end to end.
telearm_test(telearm_input_clock_tests LABELS unit
  SOURCES input_clock_test.cpp
  LIBS telearm_server telearm_motion Boost::boost Boost::system)
target_include_directories(telearm_input_clock_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
# The camera relay on /camera (camera_session.cpp); its JPEG frames come from the ffmpeg command.
telearm_test(telearm_camera_relay_tests LABELS unit
  SOURCES camera_relay_test.cpp
  LIBS telearm_server Boost::boost Boost::system)
target_include_directories(telearm_camera_relay_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
