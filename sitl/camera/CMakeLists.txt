# sitl/camera: software ray-casting camera over sitl/environments (host only).
find_package(Threads REQUIRED)
canopy_host_library(sitl_camera SOURCES camera.cpp async_renderer.cpp DEPS canopy::sitl_environments Threads::Threads)
add_executable(canopy-render render_main.cpp)
target_compile_options(canopy-render PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(canopy-render PRIVATE canopy::sitl_camera)
canopy_test(camera_async_test SOURCES async_renderer_test.cpp DEPS canopy::sitl_camera)
canopy_test(camera_reference_test SOURCES camera_reference_test.cpp DEPS canopy::sitl_camera)
