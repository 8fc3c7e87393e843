# DroneCAN codec and bus benchmarks; results in docs/performance.md ("## DroneCAN", "## Bus").
if(TARGET canopy::socketcan)
  find_package(Threads REQUIRED)
  add_executable(dronecan_bench dronecan_bench.cpp)
  target_include_directories(dronecan_bench PRIVATE ${CMAKE_SOURCE_DIR})
  target_compile_options(dronecan_bench PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(dronecan_bench PRIVATE canopy::dronecan canopy::socketcan benchmark::benchmark Threads::Threads)

  add_executable(bus_budget bus_budget.cpp)
  target_include_directories(bus_budget PRIVATE ${CMAKE_SOURCE_DIR})
  target_compile_options(bus_budget PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(bus_budget PRIVATE canopy::dronecan canopy::socketcan)

  add_executable(codec_count codec_count.cpp)
  target_include_directories(codec_count PRIVATE ${CMAKE_SOURCE_DIR})
  target_compile_options(codec_count PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(codec_count PRIVATE canopy::dronecan)
endif()
