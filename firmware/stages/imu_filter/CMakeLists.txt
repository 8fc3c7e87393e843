canopy_module(stage_imu_filter SOURCES imu_filter.cpp
  DEPS canopy::topics canopy::params canopy::control canopy::hal canopy::base)
