canopy_test(dronecan_test SOURCES dronecan_test.cpp DEPS canopy::dronecan)
