# fuzz: libFuzzer targets (see fuzz/fuzz.hpp). Only with CANOPY_FUZZ (the `fuzz` preset: clang,
# every translation unit instrumented with -fsanitize=fuzzer-no-link,address,undefined by
# cmake/Canopy.cmake); each target links libFuzzer's main. `cmake --build --preset fuzz` builds
# them all (target canopy_fuzz); scripts/fuzz runs each for a bounded time.
find_package(nlohmann_json REQUIRED)
add_custom_target(canopy_fuzz)
function(canopy_fuzzer name)
  cmake_parse_arguments(F "" "" "DEPS" ${ARGN})
  add_executable(fuzz_${name} ${name}_fuzz.cpp)
  target_include_directories(fuzz_${name} PRIVATE ${CMAKE_SOURCE_DIR})
  target_compile_options(fuzz_${name} PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(fuzz_${name} PRIVATE ${F_DEPS})
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  set_target_properties(fuzz_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  add_dependencies(canopy_fuzz fuzz_${name})
endfunction()

canopy_fuzzer(dronecan DEPS canopy::dronecan)
canopy_fuzzer(model DEPS canopy::nn_format canopy::nn_tools)
canopy_fuzzer(mission DEPS canopy::sitl_mission)
canopy_fuzzer(airframe DEPS canopy::sitl_airframe)
canopy_fuzzer(cli DEPS canopy::console canopy::params)
canopy_fuzzer(params DEPS canopy::params)
canopy_fuzzer(hil DEPS canopy::hil)
canopy_fuzzer(ppm DEPS canopy::nn_tools)
canopy_fuzzer(mavlink DEPS canopy::mavlink)
