# SITL board: canopy-fw, the firmware as a process on the DroneCAN bus (see README.md).
canopy_host_library(board_sitl SOURCES sitl_board.cpp log_dir.cpp
  DEPS canopy::hal canopy::vehicle canopy::sitl_camera_link canopy::nn_engine canopy::nn_format canopy::gcs)
target_compile_options(canopy_board_sitl PRIVATE -fno-rtti)
find_package(nlohmann_json REQUIRED)
target_link_libraries(canopy_board_sitl PRIVATE nlohmann_json::nlohmann_json)

add_executable(canopy-fw main.cpp mavlink_port.cpp flight_log.cpp)
# Same discipline as the firmware modules it links (their classes carry no RTTI).
target_compile_options(canopy-fw PRIVATE ${CANOPY_WARNINGS} -fno-exceptions -fno-rtti)
target_link_libraries(canopy-fw PRIVATE canopy::board_sitl canopy::flight canopy::dronecan_node
                      canopy::socketcan canopy::gcs canopy::udp canopy::ulog canopy::ulog_file)
canopy_test(board_sitl_camera_test SOURCES slot_camera_test.cpp DEPS canopy::board_sitl)
canopy_test(board_sitl_log_dir_test SOURCES log_dir_test.cpp DEPS canopy::board_sitl)
