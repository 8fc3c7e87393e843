# V4L2 capture camera: Linux only (host build for its tests, and the linux-aarch64 board).
if(NOT CANOPY_HOST AND NOT CANOPY_BOARD STREQUAL "linux-aarch64")
  return()
endif()
canopy_module(v4l2 SOURCES v4l2.cpp DEPS canopy::base canopy::hal)
