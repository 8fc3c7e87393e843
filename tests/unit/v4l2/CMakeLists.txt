if(TARGET canopy::v4l2)
  canopy_test(v4l2_test SOURCES v4l2_test.cpp DEPS canopy::v4l2)
endif()
