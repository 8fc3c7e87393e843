canopy_module(scheduler SOURCES scheduler.cpp DEPS canopy::base canopy::hal)
