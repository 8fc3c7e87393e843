canopy_module(gcs SOURCES gcs.cpp gcs_vehicle.cpp gcs_offboard.cpp gcs_mission.cpp gcs_logs.cpp DEPS canopy::mavlink canopy::params canopy::topics canopy::vehicle canopy::hal canopy::base)
