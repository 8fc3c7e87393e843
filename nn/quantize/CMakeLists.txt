# nn/quantize: post-training int8 quantisation (mtrl-quantize) and int8-vs-float comparison
# (mtrl-compare). Host only.
if(CANOPY_HOST)
  find_package(nlohmann_json 3 REQUIRED)
  canopy_host_library(nn_quantize SOURCES quantize.cpp
    DEPS canopy::nn_tools canopy::nn_engine canopy::nn_format canopy::nn_model
         nlohmann_json::nlohmann_json)

  add_executable(mtrl-quantize mtrl_quantize.cpp)
  target_compile_options(mtrl-quantize PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(mtrl-quantize PRIVATE canopy::nn_quantize)

  add_executable(mtrl-compare mtrl_compare.cpp)
  target_compile_options(mtrl-compare PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(mtrl-compare PRIVATE canopy::nn_quantize)
endif()
