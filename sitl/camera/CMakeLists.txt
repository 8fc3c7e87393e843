# sitl/camera: software ray-casting camera over sitl/environments (host only).
canopy_host_library(sitl_camera SOURCES camera.cpp DEPS canopy::sitl_environments)
add_executable(canopy-render render_main.cpp)
target_compile_options(canopy-render PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(canopy-render PRIVATE canopy::sitl_camera)
