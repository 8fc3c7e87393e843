# sitl/launcher: the `canopy` command (run: headless mission; fly: ncurses TUI).
find_package(nlohmann_json REQUIRED)
find_package(Curses REQUIRED)
# Binary and model lookup (declared in launcher.hpp), also linked by sitl/evaluate: no curses.
canopy_host_library(sitl_launcher_lookup SOURCES lookup.cpp)
# Source tree fallback for nn/models (and any tree_dirs() folder).
target_compile_definitions(canopy_sitl_launcher_lookup PRIVATE CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
canopy_host_library(sitl_launcher SOURCES launcher.cpp tui.cpp
  DEPS canopy::sitl_launcher_lookup canopy::sitl_mission canopy::sitl_camera_link canopy::sitl_environments canopy::socketcan canopy::nn_format
       nlohmann_json::nlohmann_json ${CURSES_LIBRARIES})
target_include_directories(canopy_sitl_launcher SYSTEM PRIVATE ${CURSES_INCLUDE_DIRS})
add_executable(canopy main.cpp)
target_compile_options(canopy PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(canopy PRIVATE canopy::sitl_launcher)
set_target_properties(canopy PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
