# sitl/sensors: simulated CAN sensor nodes and ESCs (host only).
canopy_host_library(sitl_sensors SOURCES sensors.cpp DEPS canopy::sitl_airframe canopy::dronecan)
canopy_test(sitl_sensors_test SOURCES sensors_test.cpp DEPS canopy::sitl_sensors)
