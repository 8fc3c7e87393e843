# POSIX file sink for firmware/ulog: host and linux-* boards.
if(CANOPY_HOST OR CANOPY_BOARD MATCHES "^linux")
  canopy_module(ulog_file SOURCES ulog_file.cpp DEPS canopy::ulog)
endif()
