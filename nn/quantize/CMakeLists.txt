# nn/quantize: post-training int8 quantisation (mtrl-quantize) and int8-vs-float comparison
# (mtrl-compare). Host only.
if(CANOPY_HOST)
  find_package(nlohmann_json 3 REQUIRED)
  canopy_host_library(nn_quantize SOURCES quantize.cpp
    DEPS canopy::nn_tools canopy::nn_engine canopy::nn_format canopy::nn_model
         nlohmann_json::nlohmann_json Eigen3::Eigen)
  # The input statistics for GPTQ rounding are Eigen matrix products: let them use AVX2/FMA on
  # x86 hosts (the int8 engine's optimised kernels already require AVX2 there).
  if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
    target_compile_options(canopy_nn_quantize PRIVATE -mavx2 -mfma)
  endif()
  # Unoptimised Eigen would make a Debug/ASan mtrl-quantize take minutes for fc1's 2304x2304
  # factorisation (tests/nn_train runs it there): optimise this library in every build type.
  target_compile_options(canopy_nn_quantize PRIVATE $<$<CONFIG:Debug>:-O2>)

  add_executable(mtrl-quantize mtrl_quantize.cpp)
  target_compile_options(mtrl-quantize PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(mtrl-quantize PRIVATE canopy::nn_quantize)

  add_executable(mtrl-compare mtrl_compare.cpp)
  target_compile_options(mtrl-compare PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(mtrl-compare PRIVATE canopy::nn_quantize)
endif()
