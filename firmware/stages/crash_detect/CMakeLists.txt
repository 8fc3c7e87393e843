canopy_module(stage_crash_detect SOURCES crash_detect.cpp DEPS canopy::math canopy::base)
