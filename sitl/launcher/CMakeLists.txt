# sitl/launcher: the `canopy` command (run: headless mission; fly: ncurses TUI).
find_package(nlohmann_json REQUIRED)
find_package(Curses REQUIRED)
canopy_host_library(sitl_launcher SOURCES launcher.cpp tui.cpp
  DEPS canopy::sitl_mission canopy::socketcan canopy::nn_format nlohmann_json::nlohmann_json ${CURSES_LIBRARIES})
# Source tree fallback for the default model (nn/models).
target_compile_definitions(canopy_sitl_launcher PRIVATE CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_include_directories(canopy_sitl_launcher SYSTEM PRIVATE ${CURSES_INCLUDE_DIRS})
add_executable(canopy main.cpp)
target_compile_options(canopy PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(canopy PRIVATE canopy::sitl_launcher)
set_target_properties(canopy PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
