# The linux-aarch64 board's POSIX pieces (params file, clock, real-time setup), tested on any
# Linux build (host, and the aarch64 build under qemu-aarch64-static).
if(CANOPY_HOST OR CANOPY_BOARD MATCHES "^linux")
  canopy_test(drivers_linux_board_test SOURCES linux_board_test.cpp
              ${CMAKE_SOURCE_DIR}/boards/linux-aarch64/linux_board.cpp
              DEPS canopy::hal canopy::nn_format canopy::nn_engine)
  if(CANOPY_SANITIZE)
    target_compile_options(drivers_linux_board_test PRIVATE -fno-sanitize=vptr)
  endif()
endif()
