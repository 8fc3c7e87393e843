# sitl/process: fork/exec, wait, stop and capture of host tools' child processes.
canopy_host_library(sitl_process SOURCES process.cpp)
canopy_test(sitl_process_test SOURCES process_test.cpp DEPS canopy::sitl_process)
