# nn/engine: float reference, int8 reference (one op per file) and the optimised int8 engine.
# Two kernel families (optimised/): `*_optimised_int8.cpp` picks AVX2 at build time on x86
# hosts (-mavx2) and portable loops elsewhere (linux-aarch64); `*_cortexm4_int8.cpp` is the
# Armv7E-M DSP family, built for the bare-metal Cortex-M toolchains. Host-only copies test the
# other paths on the host: nn_engine_portable (optimised family without AVX2) and
# nn_engine_cortexm4 (Cortex-M4 family with dsp.hpp's C versions of the DSP instructions).
set(NN_ENGINE_COMMON_SOURCES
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
  reference/head_reference_int8.cpp)
set(NN_ENGINE_OPTIMISED_SOURCES
  optimised/widen_sub_optimised_int8.cpp
  optimised/conv_pool_optimised_int8.cpp
  optimised/fully_connected_optimised_int8.cpp)
set(NN_ENGINE_CORTEXM4_SOURCES
  optimised/widen_sub_cortexm4_int8.cpp
  optimised/conv_pool_cortexm4_int8.cpp
  optimised/fully_connected_cortexm4_int8.cpp)

if(CMAKE_SYSTEM_PROCESSOR STREQUAL "arm")  # bare-metal Cortex-M4F / M7 (both have the DSP extension)
  set(_kernels ${NN_ENGINE_CORTEXM4_SOURCES})
  # The board images build for size (-Os); the kernels are the one hot loop worth -O2.
  set_source_files_properties(${NN_ENGINE_CORTEXM4_SOURCES} PROPERTIES COMPILE_OPTIONS -O2)
else()
  set(_kernels ${NN_ENGINE_OPTIMISED_SOURCES})
endif()
canopy_module(nn_engine SOURCES ${NN_ENGINE_COMMON_SOURCES} ${_kernels}
  DEPS canopy::nn_format canopy::nn_model canopy::base)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64|i[3-6]86")
  target_compile_options(canopy_nn_engine PRIVATE -mavx2)
endif()

if(CANOPY_HOST)
  canopy_module(nn_engine_portable SOURCES ${NN_ENGINE_COMMON_SOURCES} ${NN_ENGINE_OPTIMISED_SOURCES}
    DEPS canopy::nn_format canopy::nn_model canopy::base)
  canopy_module(nn_engine_cortexm4 SOURCES ${NN_ENGINE_COMMON_SOURCES} ${NN_ENGINE_CORTEXM4_SOURCES}
    DEPS canopy::nn_format canopy::nn_model canopy::base)
endif()
