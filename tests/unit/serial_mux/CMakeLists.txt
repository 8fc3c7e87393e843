canopy_test(serial_mux_test SOURCES serial_mux_test.cpp DEPS canopy::serial_mux)
