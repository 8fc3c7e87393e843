canopy_module(stage_mixer SOURCES mixer.cpp
  DEPS canopy::stage_convert canopy::topics canopy::params canopy::control canopy::hal canopy::math canopy::base)
