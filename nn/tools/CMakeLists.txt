# nn/tools: host-only helpers and the mtrl-* command-line tools.
canopy_host_library(nn_tools SOURCES describe.cpp
  DEPS canopy::nn_engine canopy::nn_format canopy::nn_model)

add_executable(mtrl-describe mtrl_describe.cpp)
target_compile_options(mtrl-describe PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(mtrl-describe PRIVATE canopy::nn_tools)
