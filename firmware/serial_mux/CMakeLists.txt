canopy_module(serial_mux SOURCES serial_mux.cpp DEPS canopy::gcs canopy::hal canopy::base)
