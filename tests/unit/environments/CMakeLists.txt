canopy_test(environments_test SOURCES environments_test.cpp DEPS canopy::sitl_environments)
