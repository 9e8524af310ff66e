add_subdirectory(telearm)
