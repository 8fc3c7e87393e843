# estimation: header-only attitude (Mahony) and position (range + flow) estimators.
canopy_module(estimation DEPS canopy::math canopy::hal canopy::base)
