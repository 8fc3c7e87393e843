canopy_module(esc SOURCES esc.cpp DEPS canopy::base)
