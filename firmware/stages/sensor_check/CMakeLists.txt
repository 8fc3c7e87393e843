canopy_module(stage_sensor_check SOURCES sensor_check.cpp DEPS canopy::hal canopy::base)
