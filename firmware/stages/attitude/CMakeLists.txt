canopy_module(stage_attitude DEPS canopy::stage_convert canopy::topics canopy::control canopy::math)
