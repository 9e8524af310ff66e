add_subdirectory(telearm)
add_subdirectory(telearm-avrsim)
