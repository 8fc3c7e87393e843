canopy_test(autonomy_test SOURCES guidance_test.cpp DEPS canopy::autonomy)

# FlightCore in autonomous mode with a fake camera and an f405 int8 model (host only: nn tools).
if(CANOPY_HOST)
  canopy_test(autonomous_flight_test SOURCES autonomous_flight_test.cpp
    DEPS canopy::flight canopy::board_host canopy::nn_tools canopy::nn_engine canopy::nn_format)
  # Same RTTI setting as the firmware modules (UBSan's vptr check needs it to match).
  target_compile_options(autonomous_flight_test PRIVATE -fno-rtti)
endif()
