# linux-aarch64 build: the unit tests, cross-built and run under qemu-aarch64-static
# (CMAKE_CROSSCOMPILING_EMULATOR from the toolchain file; ctest --preset linux-aarch64).
# GoogleTest is built from Debian's sources (libgtest-dev ships /usr/src/googletest).
set(CANOPY_GTEST_SRC /usr/src/googletest CACHE PATH "GoogleTest sources (Debian libgtest-dev)")
if(NOT EXISTS ${CANOPY_GTEST_SRC}/CMakeLists.txt)
  message(WARNING "linux-aarch64: ${CANOPY_GTEST_SRC} missing (install libgtest-dev); no unit tests")
  return()
endif()
set(INSTALL_GTEST OFF CACHE BOOL "" FORCE)
set(BUILD_GMOCK ON CACHE BOOL "" FORCE)
add_subdirectory(${CANOPY_GTEST_SRC} ${CMAKE_BINARY_DIR}/googletest EXCLUDE_FROM_ALL)
foreach(_t gtest gtest_main gmock gmock_main)
  if(TARGET ${_t} AND NOT TARGET GTest::${_t})
    add_library(GTest::${_t} ALIAS ${_t})
  endif()
endforeach()
include(GoogleTest)

# Under qemu-aarch64-static every process start costs ~0.5 s, so here each test executable is
# ONE ctest test (all its TESTs in one run) instead of one process per TEST, and nothing runs
# at build time. This override of GoogleTest's function is local to this (cross) build.
function(gtest_discover_tests target)
  cmake_parse_arguments(D "" "" "PROPERTIES" ${ARGN})
  add_test(NAME ${target} COMMAND ${target})
  set_tests_properties(${target} PROPERTIES LABELS "unit;aarch64" TIMEOUT 300)
endfunction()

# The portable core's and the drivers' unit tests. Suites that need host-only targets are
# not part of a board: tests/unit/flight (links the SITL board and the canopy-fw process).
# A folder is skipped when absent.
foreach(_m base math esc params scheduler console vehicle estimation control dronecan
           dronecan_node socketcan drivers drivers_linux v4l2)
  if(EXISTS ${CMAKE_SOURCE_DIR}/tests/unit/${_m}/CMakeLists.txt)
    add_subdirectory(${CMAKE_SOURCE_DIR}/tests/unit/${_m} ${CMAKE_BINARY_DIR}/tests/unit/${_m})
  endif()
endforeach()
# The real-vcan suite boots User-Mode Linux with an x86 kernel: not something an aarch64 build
# can run (its SocketcanKernel.* cases skip inside socketcan_test without AF_CAN). It is
# defined in another directory, so ctest is told to ignore it (CMake 3.25 cannot set the
# property across directories).
file(WRITE ${CMAKE_BINARY_DIR}/CTestCustom.cmake
     "# written by tests/board/linux-aarch64/CMakeLists.txt\n"
     "set(CTEST_CUSTOM_TESTS_IGNORE \${CTEST_CUSTOM_TESTS_IGNORE} socketcan_kernel_uml)\n")
