canopy_module(stage_rate SOURCES rate.cpp
  DEPS canopy::stage_convert canopy::topics canopy::params canopy::control canopy::math canopy::base)
