# Build helpers shared by every module.
#
#   canopy_module(<name> [SOURCES ...] [DEPS ...] [HOST_ONLY])
#       A firmware/driver module: static library canopy_<name> (interface library when it has
#       no sources). Built with -fno-exceptions -fno-rtti everywhere, so host tests exercise the
#       same discipline boards get. Include paths are from the repository root:
#       #include "firmware/math/math.hpp".
#   canopy_host_library(<name> [SOURCES ...] [DEPS ...])
#       Host-only code (simulator, tools): exceptions and RTTI allowed.
#   canopy_test(<name> SOURCES ... [DEPS ...] [LABELS ...])
#       A GoogleTest executable; each TEST becomes one ctest test.

set(CANOPY_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
if(CANOPY_WERROR)
  list(APPEND CANOPY_WARNINGS -Werror)
endif()

if(CANOPY_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize=vptr -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# The tsan preset: ThreadSanitizer, for the tests that run threads (scripts/test builds only those).
# gcc warns that TSan does not model std::atomic_thread_fence (the local bus's seqlock uses
# fences): kept as a warning, not an error; a race TSan reports across a fence may be false.
if(CANOPY_TSAN)
  add_compile_options(-fsanitize=thread -Wno-error=tsan)
  add_link_options(-fsanitize=thread)
endif()

# The fuzz preset: every translation unit gets libFuzzer's coverage instrumentation and the
# sanitizers (UBSan with vptr: the host libraries have RTTI; firmware modules build without it,
# where clang leaves vptr out); only fuzz/ executables link libFuzzer itself.
if(CANOPY_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

function(canopy_add_module_dirs top)
  file(GLOB _dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/${top}/*)
  list(SORT _dirs)
  foreach(_d IN LISTS _dirs)
    if(IS_DIRECTORY ${_d} AND EXISTS ${_d}/CMakeLists.txt)
      add_subdirectory(${_d})
    endif()
  endforeach()
endfunction()

function(canopy_module name)
  cmake_parse_arguments(M "HOST_ONLY" "" "SOURCES;DEPS" ${ARGN})
  if(M_HOST_ONLY AND NOT CANOPY_HOST)
    return()
  endif()
  if(M_SOURCES)
    add_library(canopy_${name} STATIC ${M_SOURCES})
    target_include_directories(canopy_${name} PUBLIC ${CMAKE_SOURCE_DIR})
    target_compile_options(canopy_${name} PRIVATE ${CANOPY_WARNINGS}
      $<$<COMPILE_LANGUAGE:CXX>:-fno-exceptions -fno-rtti>)
    target_link_libraries(canopy_${name} PUBLIC ${M_DEPS})
  else()
    add_library(canopy_${name} INTERFACE)
    target_include_directories(canopy_${name} INTERFACE ${CMAKE_SOURCE_DIR})
    target_link_libraries(canopy_${name} INTERFACE ${M_DEPS})
  endif()
  add_library(canopy::${name} ALIAS canopy_${name})
endfunction()

function(canopy_host_library name)
  cmake_parse_arguments(M "" "" "SOURCES;DEPS" ${ARGN})
  add_library(canopy_${name} STATIC ${M_SOURCES})
  target_include_directories(canopy_${name} PUBLIC ${CMAKE_SOURCE_DIR})
  target_compile_options(canopy_${name} PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(canopy_${name} PUBLIC ${M_DEPS})
  add_library(canopy::${name} ALIAS canopy_${name})
endfunction()

function(canopy_test name)
  cmake_parse_arguments(T "" "" "SOURCES;DEPS;LABELS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR})
  target_compile_options(${name} PRIVATE ${CANOPY_WARNINGS})
  target_link_libraries(${name} PRIVATE ${T_DEPS} GTest::gtest GTest::gtest_main)
  set(_labels unit)
  if(T_LABELS)
    set(_labels ${T_LABELS})
  endif()
  gtest_discover_tests(${name} PROPERTIES LABELS "${_labels}" DISCOVERY_TIMEOUT 60)
endfunction()
