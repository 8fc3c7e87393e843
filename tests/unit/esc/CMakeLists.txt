canopy_test(esc_test SOURCES esc_test.cpp DEPS canopy::esc)
