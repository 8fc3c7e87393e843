# Host board: scripted hal fakes + a small quadrotor plant for unit tests and canopy-host.
canopy_host_library(board_host SOURCES host.cpp quad_model.cpp DEPS canopy::hal)
