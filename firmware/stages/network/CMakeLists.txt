canopy_module(stage_network SOURCES network.cpp
  DEPS canopy::stage_convert canopy::topics canopy::params canopy::autonomy canopy::nn_engine canopy::hal
       canopy::math canopy::base)
