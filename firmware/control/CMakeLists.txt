# control: header-only filters, rate/attitude controllers, quad-X mixer, outer loops.
canopy_module(control DEPS canopy::math canopy::base)
