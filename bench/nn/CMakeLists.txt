# MTRL engine benchmarks (nn-engine); results and commands in docs/nn.md.
add_executable(nn_bench nn_bench.cpp)
target_compile_options(nn_bench PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(nn_bench PRIVATE canopy::nn_tools canopy::nn_engine benchmark::benchmark)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  target_compile_options(nn_bench PRIVATE -mavx2)
endif()

add_executable(nn_f405_once f405_once.cpp)
target_compile_options(nn_f405_once PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(nn_f405_once PRIVATE canopy::nn_tools canopy::nn_engine_portable)

add_executable(nn_f405_once_avx2 f405_once.cpp)
target_compile_options(nn_f405_once_avx2 PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(nn_f405_once_avx2 PRIVATE canopy::nn_tools canopy::nn_engine)
