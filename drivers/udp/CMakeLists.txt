# UDP endpoint for MAVLink: Linux only (host and linux-* boards).
if(CANOPY_HOST OR CANOPY_BOARD MATCHES "^linux")
  canopy_module(udp SOURCES udp.cpp)
endif()
