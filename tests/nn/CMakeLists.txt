# MTRL engine / format / topology tests (nn-engine). nn_engine_portable_test and
# nn_engine_cortexm4_test run the same engine tests against the portable (non-AVX2) kernels and
# the Cortex-M4 family's (with C versions of the DSP instructions).
canopy_test(nn_model_test SOURCES model_test.cpp DEPS canopy::nn_tools canopy::nn_engine)
target_compile_definitions(nn_model_test PRIVATE CANOPY_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
canopy_test(nn_fixed_point_test SOURCES fixed_point_test.cpp DEPS canopy::nn_engine)
canopy_test(nn_format_test SOURCES format_test.cpp DEPS canopy::nn_tools canopy::nn_engine)
canopy_test(nn_engine_test SOURCES engine_test.cpp DEPS canopy::nn_tools canopy::nn_engine)
canopy_test(nn_engine_portable_test SOURCES engine_test.cpp
  DEPS canopy::nn_tools canopy::nn_engine_portable)
canopy_test(nn_engine_cortexm4_test SOURCES engine_test.cpp
  DEPS canopy::nn_tools canopy::nn_engine_cortexm4)

# mtrl-embed round trip: a random f405 int8 model embedded as a header at build time.
set(_nn_embed_dir ${CMAKE_CURRENT_BINARY_DIR}/gen/tests/nn)
add_custom_command(OUTPUT ${_nn_embed_dir}/embedded_f405.hpp
  COMMAND ${CMAKE_COMMAND} -E make_directory ${_nn_embed_dir}
  COMMAND mtrl-random-model --preset f405 --kind int8 --seed 9 --out ${_nn_embed_dir}/f405_test.mtrl
  COMMAND mtrl-embed --model ${_nn_embed_dir}/f405_test.mtrl --out ${_nn_embed_dir}/embedded_f405.hpp --name F405Test
  DEPENDS mtrl-random-model mtrl-embed
  COMMENT "mtrl-embed: generating tests/nn/embedded_f405.hpp")
canopy_test(nn_embed_test SOURCES embed_test.cpp ${_nn_embed_dir}/embedded_f405.hpp
  DEPS canopy::nn_tools canopy::nn_engine)
target_include_directories(nn_embed_test PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/gen)

# CLI behaviour + independent numpy check of a --dump.
add_test(NAME NnTools.InferDumpMatchesNumpyAndBadInputsAreNamed
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tools_check.sh $<TARGET_FILE_DIR:mtrl-infer>
          ${CMAKE_CURRENT_BINARY_DIR}/tools_check)
set_tests_properties(NnTools.InferDumpMatchesNumpyAndBadInputsAreNamed PROPERTIES
  LABELS unit SKIP_RETURN_CODE 77)

# nn/quantize: range equalisation and GPTQ rounding (int8acc).
if(TARGET canopy::nn_quantize)
  canopy_test(nn_quantize_test SOURCES quantize_test.cpp DEPS canopy::nn_quantize)
endif()

# int8 vs float on held-out frames, worst frame included (trains a small model; python3-torch).
if(TARGET mtrl-quantize AND TARGET mtrl-compare AND TARGET mtrl-describe)
  if(CANOPY_SANITIZE OR CMAKE_BUILD_TYPE STREQUAL "Debug")
    set(_nn_acc_quick 1)
    set(_nn_acc_timeout 900)
  else()
    set(_nn_acc_quick 0)
    set(_nn_acc_timeout 900)
  endif()
  add_test(NAME nn_int8_accuracy.worst_held_out_frame_within_budget
    COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/int8_accuracy_check.py
            $<TARGET_FILE:mtrl-quantize> $<TARGET_FILE:mtrl-compare> $<TARGET_FILE:mtrl-describe>)
  set_tests_properties(nn_int8_accuracy.worst_held_out_frame_within_budget PROPERTIES
    SKIP_RETURN_CODE 77 TIMEOUT ${_nn_acc_timeout} LABELS "nn;python"
    ENVIRONMENT "OMP_NUM_THREADS=1;NN_TRAIN_QUICK=${_nn_acc_quick}")
endif()
