canopy_test(autonomy_test SOURCES guidance_test.cpp DEPS canopy::autonomy)
