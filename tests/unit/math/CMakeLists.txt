canopy_test(math_test SOURCES math_test.cpp DEPS canopy::math)
