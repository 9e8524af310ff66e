# link/: the protocol codec (header-only, shared with the firmware), transports and session.
add_library(telearm_protocol INTERFACE)
target_include_directories(telearm_protocol INTERFACE ${PROJECT_SOURCE_DIR}/src)
