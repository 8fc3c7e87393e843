canopy_test(battery_test SOURCES battery_test.cpp DEPS canopy::battery)
