# FlightCore's cost per 1 ms step, hovering in altitude hold on the host board's plant.
add_executable(flight_step_bench flight_step_bench.cpp)
target_link_libraries(flight_step_bench PRIVATE canopy::flight canopy::board_host benchmark::benchmark)
target_include_directories(flight_step_bench PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(flight_step_bench PRIVATE ${CANOPY_WARNINGS} -fno-rtti)
# The same steps N times without Google Benchmark, for instruction counts under callgrind.
add_executable(flight_steps flight_steps.cpp)
target_link_libraries(flight_steps PRIVATE canopy::flight canopy::board_host)
target_include_directories(flight_steps PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(flight_steps PRIVATE ${CANOPY_WARNINGS} -fno-rtti)
