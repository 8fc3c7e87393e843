canopy_module(stage_mode_manager SOURCES mode_manager.cpp
  DEPS canopy::stage_convert canopy::topics canopy::params canopy::vehicle canopy::hal canopy::math canopy::base)
