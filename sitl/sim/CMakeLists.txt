# sitl/sim: the simulator process canopy-sim (host only).
find_package(nlohmann_json REQUIRED)
canopy_host_library(sitl_sim SOURCES sim.cpp options.cpp interventions.cpp
  DEPS canopy::sitl_airframe canopy::sitl_sensors canopy::sitl_world canopy::sitl_environments canopy::sitl_camera canopy::sitl_camera_link
       canopy::sitl_mission
       canopy::socketcan canopy::canlog canopy::dronecan nlohmann_json::nlohmann_json)
add_executable(canopy-sim main.cpp)
target_compile_options(canopy-sim PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(canopy-sim PRIVATE canopy::sitl_sim)
# Next to canopy-fw and canopy in the build tree's bin/ folder, where the launcher looks.
set_target_properties(canopy-sim PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
canopy_test(sitl_sim_test SOURCES sim_test.cpp DEPS canopy::sitl_sim)
