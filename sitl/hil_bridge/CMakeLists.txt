# canopy-hil: the MatekF405 image in QEMU as the firmware on the DroneCAN bus (hil_bridge.hpp).
find_package(nlohmann_json REQUIRED)
add_executable(canopy-hil main.cpp)
target_compile_options(canopy-hil PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(canopy-hil PRIVATE canopy::hil canopy::dronecan_node canopy::socketcan canopy::frame_link
                      canopy::sitl_camera_link canopy::board_sitl
                      nlohmann_json::nlohmann_json)
set_target_properties(canopy-hil PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
