# Benchmarks (Google Benchmark): one folder per topic, each with its own CMakeLists.txt.
find_package(benchmark REQUIRED)
canopy_add_module_dirs(bench)
