# sitl/camera_link: shared-memory camera frame slot (canopy-sim writes, a hal::Camera reads).
canopy_module(sitl_camera_link HOST_ONLY SOURCES camera_link.cpp DEPS canopy::hal)
canopy_test(sitl_camera_link_test SOURCES camera_link_test.cpp DEPS canopy::sitl_camera_link)
