canopy_test(udp_test SOURCES udp_test.cpp DEPS canopy::udp)
