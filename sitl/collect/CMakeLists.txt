# sitl/collect: expert pilot + MTRL dataset writer, executable canopy-collect (host only).
canopy_host_library(sitl_collect SOURCES collect.cpp DEPS canopy::sitl_camera canopy::sitl_environments canopy::sitl_splits)
add_executable(canopy-collect main.cpp)
target_compile_options(canopy-collect PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(canopy-collect PRIVATE canopy::sitl_collect)
