# api/: the station API's message registry (docs/api.md): every client message's fields, access,
# urgency and where it runs; its JSON Schema and the UI's generated TypeScript types; the typed
# commands and their decoder (commands.hpp); the typed replies and pushed messages (replies.hpp).
add_library(telearm_api STATIC commands.cpp messages.cpp replies.cpp)
target_include_directories(telearm_api PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(telearm_api PUBLIC nlohmann_json::nlohmann_json PRIVATE fmt::fmt)
telearm_warnings(telearm_api)
telearm_sanitized_glue(telearm_api)
