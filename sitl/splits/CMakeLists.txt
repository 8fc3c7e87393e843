# sitl/splits: the world seed splits of splits.json (read here, once, into compile definitions).
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/splits.json _splits)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/splits.json)
string(JSON _train_first GET "${_splits}" train 0)
string(JSON _train_last GET "${_splits}" train 1)
string(JSON _val_first GET "${_splits}" validation 0)
string(JSON _val_last GET "${_splits}" validation 1)
string(JSON _test_first GET "${_splits}" test 0)
string(JSON _test_last_type TYPE "${_splits}" test 1)
math(EXPR _after_train "${_train_last} + 1")
math(EXPR _after_val "${_val_last} + 1")
if(NOT _train_first EQUAL 0 OR NOT _val_first EQUAL _after_train OR NOT _test_first EQUAL _after_val
   OR NOT _test_last_type STREQUAL "NULL")
  message(FATAL_ERROR "sitl/splits/splits.json: train, validation and test must be consecutive ranges from 0, test open-ended")
endif()
canopy_host_library(sitl_splits SOURCES splits.cpp)
target_compile_definitions(canopy_sitl_splits PRIVATE CANOPY_VALIDATION_FIRST_SEED=${_val_first}ull
                           CANOPY_TEST_FIRST_SEED=${_test_first}ull)
canopy_test(sitl_splits_test SOURCES splits_test.cpp DEPS canopy::sitl_splits)
