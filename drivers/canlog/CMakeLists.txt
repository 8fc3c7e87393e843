# candump -L log reader/writer (stdio): host and linux-* boards.
if(CANOPY_HOST OR CANOPY_BOARD MATCHES "^linux")
  canopy_module(canlog SOURCES canlog.cpp DEPS canopy::base canopy::hal)
endif()
