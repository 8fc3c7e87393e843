canopy_module(dronecan_node SOURCES dronecan_node.cpp DEPS canopy::dronecan canopy::hal canopy::base)
