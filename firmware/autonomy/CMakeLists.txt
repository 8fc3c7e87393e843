# autonomy: header-only guidance (network outputs -> validated position/velocity setpoint).
canopy_module(autonomy DEPS canopy::math canopy::base)
