canopy_module(hal)
