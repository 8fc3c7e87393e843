canopy_module(stage_position SOURCES position.cpp
  DEPS canopy::stage_mode_manager canopy::stage_convert canopy::topics canopy::params canopy::autonomy
       canopy::control canopy::hover_thrust canopy::vehicle canopy::hal canopy::math canopy::base)
