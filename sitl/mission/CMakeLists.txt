# sitl/mission: mission script parser + scripted pilot, stick state and RC channel map.
canopy_host_library(sitl_mission SOURCES mission.cpp DEPS canopy::sitl_airframe)
canopy_test(sitl_mission_test SOURCES mission_test.cpp DEPS canopy::sitl_mission)
