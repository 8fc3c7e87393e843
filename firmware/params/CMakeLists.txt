canopy_module(params SOURCES params.cpp DEPS canopy::base canopy::hal)
