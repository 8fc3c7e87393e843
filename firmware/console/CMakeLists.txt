canopy_module(console SOURCES console.cpp DEPS canopy::base canopy::hal canopy::params canopy::scheduler)
