# Hardware-in-the-loop link (frames + lockstep devices), shared by boards and the host check.
canopy_module(hil SOURCES hil.cpp DEPS canopy::hal)
