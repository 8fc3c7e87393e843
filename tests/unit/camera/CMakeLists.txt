canopy_test(camera_test SOURCES camera_test.cpp DEPS canopy::sitl_camera)
