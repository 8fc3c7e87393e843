# Linux aarch64 board (Raspberry Pi 4 class + CAN HAT): canopy-linux, the firmware as a process.
# The SITL camera slot reader (sitl/camera_link, host-only as a module) is compiled in so the
# same binary flies against canopy-sim under qemu-aarch64-static (--camera slot:NAME).
# boards/sitl/flight_log.cpp is compiled in too: --ulog writes the log as canopy-fw does.
add_executable(canopy-linux main.cpp linux_board.cpp
  ${CMAKE_SOURCE_DIR}/sitl/camera_link/camera_link.cpp ${CMAKE_SOURCE_DIR}/boards/sitl/flight_log.cpp)
target_include_directories(canopy-linux PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(canopy-linux PRIVATE ${CANOPY_WARNINGS} -fno-exceptions -fno-rtti)
target_link_libraries(canopy-linux PRIVATE canopy::flight canopy::dronecan_node canopy::socketcan
  canopy::v4l2 canopy::nn_engine canopy::nn_format canopy::hal canopy::base canopy::ulog canopy::ulog_file pthread)
