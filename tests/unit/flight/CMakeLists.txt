canopy_test(flight_core_test SOURCES flight_core_test.cpp DEPS canopy::flight canopy::stage_imu_filter canopy::stage_mode_manager canopy::board_host)
# Same RTTI setting as the firmware modules (UBSan's vptr check needs it to match).
target_compile_options(flight_core_test PRIVATE -fno-rtti)

# canopy-fw as a process on a local bus (lockstep, flags, console, params file).
find_package(nlohmann_json REQUIRED)
canopy_test(sitl_fw_test SOURCES sitl_fw_test.cpp
  DEPS canopy::board_sitl canopy::socketcan canopy::dronecan nlohmann_json::nlohmann_json)
target_compile_definitions(sitl_fw_test PRIVATE CANOPY_FW_PATH="$<TARGET_FILE:canopy-fw>")
add_dependencies(sitl_fw_test canopy-fw)
# The bus handle comes from a -fno-rtti module: keep UBSan's vptr check meaningful by matching it.
target_compile_options(sitl_fw_test PRIVATE -fno-rtti)

# canopy-host as a process with a scripted CLI session.
canopy_test(host_cli_test SOURCES host_cli_test.cpp)
target_compile_definitions(host_cli_test PRIVATE CANOPY_HOST_PATH="$<TARGET_FILE:canopy-host>")
add_dependencies(host_cli_test canopy-host)
target_compile_definitions(flight_core_test PRIVATE
  CANOPY_FLIGHT_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data")
