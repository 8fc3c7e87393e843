canopy_test(sensor_check_test SOURCES sensor_check_test.cpp DEPS canopy::stage_sensor_check)
