canopy_test(params_test SOURCES params_test.cpp DEPS canopy::params)
