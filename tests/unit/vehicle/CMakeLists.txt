canopy_test(vehicle_test SOURCES vehicle_test.cpp DEPS canopy::vehicle)
target_compile_options(vehicle_test PRIVATE -fno-rtti)
