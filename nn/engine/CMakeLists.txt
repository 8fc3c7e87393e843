# nn/engine: float reference, int8 reference (one op per file) and the optimised int8 engine.
# The optimised kernels pick AVX2 at build time on x86 hosts (-mavx2); other targets (ARM)
# compile the portable path. nn_engine_portable builds the same sources without AVX2 so host
# tests check the portable path too.
set(NN_ENGINE_SOURCES
  fixed_point.cpp
  prepare_int8.cpp
  float_engine.cpp
  int8_reference_engine.cpp
  int8_engine.cpp
  reference/conv_reference_f32.cpp
  reference/relu_reference_f32.cpp
  reference/maxpool_reference_f32.cpp
  reference/dense_reference_f32.cpp
  reference/conv_reference_int8.cpp
  reference/maxpool_reference_int8.cpp
  reference/fully_connected_reference_int8.cpp
  reference/head_reference_int8.cpp
  optimised/widen_sub_optimised_int8.cpp
  optimised/conv_pool_optimised_int8.cpp
  optimised/fully_connected_optimised_int8.cpp)

canopy_module(nn_engine SOURCES ${NN_ENGINE_SOURCES}
  DEPS canopy::nn_format canopy::nn_model canopy::base)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64|i[3-6]86")
  target_compile_options(canopy_nn_engine PRIVATE -mavx2)
endif()

if(CANOPY_HOST)
  canopy_module(nn_engine_portable SOURCES ${NN_ENGINE_SOURCES}
    DEPS canopy::nn_format canopy::nn_model canopy::base)
endif()
