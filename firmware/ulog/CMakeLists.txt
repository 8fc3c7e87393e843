canopy_module(ulog SOURCES ulog.cpp DEPS canopy::base canopy::params)
