# MAVLink link budget and codec cost; results in docs/performance.md ("## MAVLink").
add_executable(mavlink_budget mavlink_budget.cpp)
target_include_directories(mavlink_budget PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(mavlink_budget PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(mavlink_budget PRIVATE canopy::mavlink)
add_executable(mavlink_bench mavlink_bench.cpp)
target_include_directories(mavlink_bench PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(mavlink_bench PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(mavlink_bench PRIVATE canopy::mavlink canopy::gcs benchmark::benchmark)
