# nn/tools: host-only helpers and the mtrl-* command-line tools.
canopy_host_library(nn_tools SOURCES describe.cpp files.cpp models.cpp
  DEPS canopy::nn_format canopy::nn_model)
# (nn_tools uses engine headers only; executables pick canopy::nn_engine or nn_engine_portable.)

add_executable(mtrl-describe mtrl_describe.cpp)
target_compile_options(mtrl-describe PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(mtrl-describe PRIVATE canopy::nn_tools canopy::nn_engine)
