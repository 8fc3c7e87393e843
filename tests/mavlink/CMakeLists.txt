# firmware/mavlink against node-mavlink (npm, installed by the test into its build directory):
# mavlink-codec-check exposes the codec on stdin/stdout; node_interop.js drives both directions.
add_executable(mavlink-codec-check codec_check.cpp)
target_include_directories(mavlink-codec-check PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_options(mavlink-codec-check PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(mavlink-codec-check PRIVATE canopy::mavlink)

add_test(NAME mavlink_node_interop
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/node_interop.sh $<TARGET_FILE:mavlink-codec-check>
                 ${CMAKE_CURRENT_BINARY_DIR}/npm)
set_tests_properties(mavlink_node_interop PROPERTIES LABELS "interop" TIMEOUT 180 SKIP_RETURN_CODE 77)
