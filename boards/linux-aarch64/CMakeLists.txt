# Linux aarch64 board (Raspberry Pi 4 class + CAN HAT): canopy-linux, the firmware as a process.
add_executable(canopy-linux main.cpp linux_board.cpp)
target_include_directories(canopy-linux PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(canopy-linux PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(canopy-linux PRIVATE canopy::flight canopy::dronecan_node canopy::socketcan
  canopy::base pthread)
