canopy_test(flight_core_test SOURCES flight_core_test.cpp DEPS canopy::flight canopy::board_host)
