canopy_test(hover_thrust_test SOURCES hover_thrust_test.cpp DEPS canopy::hover_thrust)
