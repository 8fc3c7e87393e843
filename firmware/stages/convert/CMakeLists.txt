canopy_module(stage_convert DEPS canopy::topics canopy::math Eigen3::Eigen)
