# tests/nn_train: the training and quantisation pipeline end to end (nn/train Python scripts,
# mtrl-quantize, mtrl-compare, mtrl-infer). Each script exits 77 -- reported by ctest as
# skipped -- with a message naming the Debian package when torch or numpy cannot be imported.
set(CANOPY_PYTHON /usr/bin/python3 CACHE FILEPATH "Python interpreter that sees python3-torch")
if(NOT EXISTS ${CANOPY_PYTHON})
  find_program(CANOPY_PYTHON_FOUND python3 REQUIRED)
  set(CANOPY_PYTHON ${CANOPY_PYTHON_FOUND})
endif()

# Debug/ASan builds run the C++ engines much slower: the scripts then use fewer frames.
if(CANOPY_SANITIZE OR CMAKE_BUILD_TYPE STREQUAL "Debug")
  set(NN_TRAIN_QUICK 1)
else()
  set(NN_TRAIN_QUICK 0)
endif()
# Sanitized binaries (CANOPY_SANITIZE, as the sitl-asan preset sets): test_pipeline_ci.py flies a
# shorter autonomous step, the renderer and firmware being several times slower.
if(CANOPY_SANITIZE)
  set(NN_TRAIN_SANITIZED 1)
else()
  set(NN_TRAIN_SANITIZED 0)
endif()

function(nn_train_test name script)
  add_test(NAME nn_train.${name}
           COMMAND ${CANOPY_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/${script} ${ARGN})
  set(_timeout 180)
  if(NN_TRAIN_QUICK)
    set(_timeout 600)
  endif()
  set_tests_properties(nn_train.${name} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT ${_timeout}
                       LABELS "nn;python" ENVIRONMENT "OMP_NUM_THREADS=1;NN_TRAIN_QUICK=${NN_TRAIN_QUICK};NN_TRAIN_SANITIZED=${NN_TRAIN_SANITIZED}")
endfunction()

# Tests that run Python only (no binary of this project): a sanitized build has nothing of its
# own in them, so they are registered in unsanitized builds only (the sitl preset runs them; CI
# time on 2 cores).
function(nn_train_python_test name script)
  if(NOT CANOPY_SANITIZE)
    nn_train_test(${name} ${script} ${ARGN})
  endif()
endfunction()

nn_train_python_test(training_smoke_and_resume test_training_smoke_and_resume.py)
nn_train_python_test(train_multi_data test_train_multi_data.py)
# torchrun with 2 gloo processes against one process (DistributedDataParallel, resume 2 -> 1).
nn_train_python_test(train_distributed test_train_distributed.py)
nn_train_python_test(train_seed_splits test_train_seed_splits.py)
nn_train_python_test(augment test_augment.py)
if(TARGET mtrl-quantize)
  nn_train_test(dataset_rejects_bad_input test_dataset_rejects_bad_input.py
                $<TARGET_FILE:mtrl-quantize>)
else()
  nn_train_test(dataset_rejects_bad_input test_dataset_rejects_bad_input.py)
endif()
if(TARGET mtrl-describe)
  nn_train_test(topology_matches_describe test_topology_matches_describe.py
                $<TARGET_FILE:mtrl-describe>)
endif()
if(TARGET mtrl-infer)
  nn_train_test(float_engine_matches_pytorch test_float_engine_matches_pytorch.py
                $<TARGET_FILE:mtrl-infer> $<TARGET_FILE:mtrl-describe>)
endif()
if(TARGET mtrl-quantize AND TARGET mtrl-compare AND TARGET mtrl-infer)
  nn_train_test(int8_matches_float test_int8_matches_float.py $<TARGET_FILE:mtrl-quantize>
                $<TARGET_FILE:mtrl-compare> $<TARGET_FILE:mtrl-infer> $<TARGET_FILE:mtrl-describe>)
endif()
if(TARGET mtrl-infer)
  nn_train_test(shipped_model_beats_constant test_shipped_model_beats_constant.py
                $<TARGET_FILE:mtrl-infer>)
endif()
nn_train_python_test(heading_labels test_heading_labels.py)
if(TARGET mtrl-infer)
  nn_train_test(pilotnet_export test_pilotnet_export.py $<TARGET_FILE:mtrl-infer>)
endif()
if(TARGET mtrl-constant-model AND TARGET mtrl-infer)
  nn_train_test(constant_model test_constant_model.py $<TARGET_FILE:mtrl-constant-model>
                $<TARGET_FILE:mtrl-infer>)
endif()
# CI-sized autonomy pipeline: collect 1 min, train 1 epoch, export, quantise, infer (+ fly 60 s,
# 15 s when sanitized, when the launcher is built).
if(TARGET canopy-collect AND TARGET mtrl-quantize AND TARGET mtrl-infer)
  if(TARGET canopy)
    nn_train_test(pipeline_ci test_pipeline_ci.py $<TARGET_FILE:canopy-collect>
                  $<TARGET_FILE:mtrl-quantize> $<TARGET_FILE:mtrl-infer> $<TARGET_FILE:canopy>)
  else()
    nn_train_test(pipeline_ci test_pipeline_ci.py $<TARGET_FILE:canopy-collect>
                  $<TARGET_FILE:mtrl-quantize> $<TARGET_FILE:mtrl-infer>)
  endif()
endif()
if(TARGET canopy-collect AND TARGET mtrl-quantize AND TARGET mtrl-compare AND TARGET mtrl-infer)
  nn_train_test(blend test_blend.py $<TARGET_FILE:mtrl-quantize> $<TARGET_FILE:mtrl-compare>
                $<TARGET_FILE:mtrl-infer> $<TARGET_FILE:canopy-collect>)
endif()
if(TARGET canopy-collect AND TARGET mtrl-infer)
  nn_train_test(forest_models_beat_forward test_forest_models_beat_forward.py
                $<TARGET_FILE:canopy-collect> $<TARGET_FILE:mtrl-infer>)
endif()
