# nn/tools: host-only helpers (canopy::nn_tools, engine headers only: each executable links
# canopy::nn_engine or canopy::nn_engine_portable) and the mtrl-* command-line tools.
if(NOT CANOPY_HOST)
  return()  # host-only tools; board builds use nn/engine + nn/format (+ mtrl-embed headers)
endif()

canopy_host_library(nn_tools SOURCES describe.cpp files.cpp models.cpp embed.cpp
  DEPS canopy::nn_format canopy::nn_model)

foreach(_tool describe infer embed random-model constant-model)
  string(REPLACE "-" "_" _src "${_tool}")
  add_executable(mtrl-${_tool} mtrl_${_src}.cpp)
  target_compile_options(mtrl-${_tool} PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(mtrl-${_tool} PRIVATE canopy::nn_tools canopy::nn_engine)
endforeach()
