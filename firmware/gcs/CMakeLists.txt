canopy_module(gcs SOURCES gcs.cpp DEPS canopy::mavlink canopy::params canopy::base)
