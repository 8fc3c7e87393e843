# sitl/evaluate: canopy-evaluate, the paper's Table 1 harness (host only).
find_package(nlohmann_json REQUIRED)
canopy_host_library(sitl_evaluate SOURCES options.cpp statistics.cpp flight.cpp table.cpp evaluate.cpp slurm.cpp
  DEPS canopy::mavlink canopy::sitl_camera_link canopy::sitl_environments canopy::sitl_launcher_lookup canopy::sitl_process canopy::sitl_splits canopy::socketcan nlohmann_json::nlohmann_json)
add_executable(canopy-evaluate main.cpp)
target_compile_options(canopy-evaluate PRIVATE ${CANOPY_WARNINGS})
target_link_libraries(canopy-evaluate PRIVATE canopy::sitl_evaluate)
# Next to canopy, canopy-sim in bin/, where the launcher looks.
set_target_properties(canopy-evaluate PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
canopy_test(sitl_evaluate_test SOURCES evaluate_test.cpp DEPS canopy::sitl_evaluate nlohmann_json::nlohmann_json)
target_compile_definitions(sitl_evaluate_test PRIVATE CANOPY_EVALUATE_BIN="$<TARGET_FILE:canopy-evaluate>"
                           CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(sitl_evaluate_test canopy-evaluate canopy-sim)
canopy_test(sitl_evaluate_split_test SOURCES split_flag_test.cpp DEPS canopy::sitl_evaluate)
if(TARGET canopy-fw)
  add_dependencies(sitl_evaluate_test canopy-fw)
endif()
# The Slurm backend on a real single-node cluster (skips without slurm-wlm, munge or root).
# Unsanitized builds only: it flies 18 campaign flights (~60 s in the sitl preset, past 300 s
# sanitized on 2 cores); the sanitizers see the same harness code in sitl_evaluate_test.
if(NOT CANOPY_SANITIZE)
  add_test(NAME sitl_evaluate_slurm COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/slurm_test.sh $<TARGET_FILE:canopy-evaluate>
           ${CMAKE_SOURCE_DIR}/scripts/slurm-local)
  set_tests_properties(sitl_evaluate_slurm PROPERTIES LABELS slurm SKIP_RETURN_CODE 77 TIMEOUT 300 RUN_SERIAL TRUE)
endif()
