# sitl/environments: procedural worlds (forest, mountain, plain) and their queries (host only).
canopy_host_library(sitl_environments SOURCES environments.cpp DEPS canopy::sitl_world Eigen3::Eigen)
