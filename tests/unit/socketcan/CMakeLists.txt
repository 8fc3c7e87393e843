if(TARGET canopy::socketcan)
  canopy_test(socketcan_test SOURCES socketcan_test.cpp DEPS canopy::socketcan)
endif()
