canopy_test(crash_detect_test SOURCES crash_detect_test.cpp DEPS canopy::stage_crash_detect)
