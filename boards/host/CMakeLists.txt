# Host board: scripted hal fakes + a small quadrotor plant for unit tests and canopy-host.
canopy_host_library(board_host SOURCES host.cpp quad_model.cpp DEPS canopy::hal)
# Implements hal interfaces the -fno-rtti firmware calls: same RTTI setting (UBSan vptr).
target_compile_options(canopy_board_host PRIVATE -fno-rtti)

# canopy-host: FlightCore with a fake clock, the plant and the CLI on stdin/stdout.
add_executable(canopy-host main.cpp)
target_compile_options(canopy-host PRIVATE ${CANOPY_WARNINGS} -fno-rtti)
target_link_libraries(canopy-host PRIVATE canopy::board_host canopy::flight)
