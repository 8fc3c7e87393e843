canopy_module(stage_attitude DEPS canopy::stage_convert canopy::topics canopy::params canopy::control canopy::math)
