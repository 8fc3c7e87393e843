# SocketCAN + userspace shared-memory bus: Linux only (host and linux-* boards).
if(CANOPY_HOST OR CANOPY_BOARD MATCHES "^linux")
  canopy_module(socketcan SOURCES socketcan.cpp DEPS canopy::dronecan canopy::base canopy::hal)
endif()
