# Logger cost per 1 kHz tick and bytes per second at the default profile; results in
# docs/performance.md ("## Flight log (ULog)").
add_executable(ulog_bench ulog_bench.cpp)
target_include_directories(ulog_bench PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(ulog_bench PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(ulog_bench PRIVATE canopy::ulog benchmark::benchmark)
add_executable(ulog_ticks ulog_ticks.cpp)
target_include_directories(ulog_ticks PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(ulog_ticks PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(ulog_ticks PRIVATE canopy::ulog)
