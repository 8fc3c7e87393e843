canopy_test(dronecan_node_test SOURCES dronecan_node_test.cpp DEPS canopy::dronecan_node)
