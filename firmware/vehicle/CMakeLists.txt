canopy_module(vehicle SOURCES vehicle.cpp DEPS canopy::base)
