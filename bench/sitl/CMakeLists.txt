# SITL real-time factor at 1 kHz physics + 1 kHz control, three ways in one run (physics alone,
# over the userspace bus, over vcan in UML); results in docs/performance.md ("## SITL").
if(TARGET canopy-fw AND TARGET canopy AND TARGET canopy-sim)
  find_package(nlohmann_json REQUIRED)
  add_executable(sitl_bench sitl_bench.cpp)
  target_include_directories(sitl_bench PRIVATE ${CMAKE_SOURCE_DIR})
  target_compile_options(sitl_bench PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(sitl_bench PRIVATE canopy::sitl_sensors canopy::dronecan benchmark::benchmark
                        nlohmann_json::nlohmann_json)
  target_compile_definitions(sitl_bench PRIVATE
    CANOPY_LAUNCHER="$<TARGET_FILE:canopy>"
    CANOPY_FW_PATH="$<TARGET_FILE:canopy-fw>"
    CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  add_dependencies(sitl_bench canopy canopy-sim canopy-fw)
endif()
