canopy_test(base_test SOURCES base_test.cpp DEPS canopy::base)
