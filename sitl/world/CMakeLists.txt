# sitl/world: ground + trunk geometry and collision events (host only).
canopy_host_library(sitl_world SOURCES world.cpp DEPS canopy::sitl_airframe)
canopy_test(sitl_world_test SOURCES world_test.cpp DEPS canopy::sitl_world)
