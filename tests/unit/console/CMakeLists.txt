canopy_test(console_test SOURCES console_test.cpp DEPS canopy::console)
