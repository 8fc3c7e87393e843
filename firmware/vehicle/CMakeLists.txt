canopy_module(vehicle SOURCES vehicle.cpp DEPS canopy::params canopy::base)
