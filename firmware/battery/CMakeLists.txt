# battery: the flight pack's state and warning level from its monitor's samples.
canopy_module(battery SOURCES battery.cpp DEPS canopy::params canopy::topics canopy::hal canopy::base)
