canopy_test(collect_test SOURCES collect_test.cpp DEPS canopy::sitl_collect)
target_compile_definitions(collect_test PRIVATE CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                           CANOPY_COLLECT_EXE="$<TARGET_FILE:canopy-collect>")
add_dependencies(collect_test canopy-collect)
canopy_test(collect_splits_test SOURCES collect_splits_test.cpp DEPS canopy::sitl_collect)
