# MTRL engine / format / topology tests (nn-engine). nn_engine_portable_test runs the same
# engine tests against the portable (non-AVX2) kernels.
canopy_test(nn_model_test SOURCES model_test.cpp DEPS canopy::nn_tools canopy::nn_engine)
target_compile_definitions(nn_model_test PRIVATE CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
canopy_test(nn_fixed_point_test SOURCES fixed_point_test.cpp DEPS canopy::nn_engine)
canopy_test(nn_format_test SOURCES format_test.cpp DEPS canopy::nn_tools canopy::nn_engine)
canopy_test(nn_engine_test SOURCES engine_test.cpp DEPS canopy::nn_tools canopy::nn_engine)
canopy_test(nn_engine_portable_test SOURCES engine_test.cpp
  DEPS canopy::nn_tools canopy::nn_engine_portable)
