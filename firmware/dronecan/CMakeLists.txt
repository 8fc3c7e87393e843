canopy_module(dronecan SOURCES dronecan.cpp DEPS canopy::base canopy::hal)
