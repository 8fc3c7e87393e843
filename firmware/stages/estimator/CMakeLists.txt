canopy_module(stage_estimator SOURCES estimator.cpp
  DEPS canopy::stage_convert canopy::topics canopy::params canopy::estimation canopy::hal canopy::math canopy::base)
