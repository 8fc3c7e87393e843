canopy_test(dronecan_node_test SOURCES dronecan_node_test.cpp DEPS canopy::dronecan_node)
target_compile_options(dronecan_node_test PRIVATE -fno-rtti)  # node classes carry no RTTI (UBSan vptr)
