# Test tree: unit/<module>/ (GoogleTest, host), integration/ (SITL flights over the bus),
# bus/ (real vcan inside User-Mode Linux), board/<board>/ (QEMU). Every folder with a
# CMakeLists.txt is picked up.
canopy_add_module_dirs(tests/unit)
foreach(_sub integration bus board nn nn_train ulog mavlink install)
  if(EXISTS ${CMAKE_SOURCE_DIR}/tests/${_sub}/CMakeLists.txt)
    add_subdirectory(${_sub})
  endif()
endforeach()
