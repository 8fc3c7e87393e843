canopy_test(vehicle_test SOURCES vehicle_test.cpp DEPS canopy::vehicle)
