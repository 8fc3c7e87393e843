canopy_test(mavlink_test SOURCES mavlink_test.cpp DEPS canopy::mavlink)
