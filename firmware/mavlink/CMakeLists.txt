canopy_module(mavlink SOURCES mavlink.cpp sha256.cpp DEPS canopy::base)
