# Camera renderer benchmark (ms/frame per environment and size); results in docs/results.md.
if(TARGET canopy::sitl_camera)
  add_executable(camera_bench camera_bench.cpp)
  target_include_directories(camera_bench PRIVATE ${CMAKE_SOURCE_DIR})
  target_compile_options(camera_bench PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(camera_bench PRIVATE canopy::sitl_camera benchmark::benchmark)
endif()
