# arm-none-eabi GCC 12 (Debian gcc-arm-none-eabi + libnewlib-arm-none-eabi) for Cortex-M4F
# (STM32F4: hard-float FPv4-SP). Size-oriented, no exceptions/RTTI, newlib-nano, unused
# sections dropped at link time. The Cortex-M7 file sets CANOPY_ARM_CPU_FLAGS and includes this.
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)

if(NOT DEFINED CANOPY_ARM_CPU_FLAGS)
  set(CANOPY_ARM_CPU_FLAGS "-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard")
endif()

set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_CXX_COMPILER arm-none-eabi-g++)
set(CMAKE_ASM_COMPILER arm-none-eabi-gcc)
set(CMAKE_OBJCOPY arm-none-eabi-objcopy CACHE FILEPATH "objcopy")
set(CMAKE_SIZE arm-none-eabi-size CACHE FILEPATH "size")
# No OS to run a test program on: try_compile builds static libraries only.
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)

# -imacros: 32-bit integer types as `int`, as on the host (see arm-none-eabi-stdint.h).
# EIGEN_MAX_STATIC_ALIGN_BYTES=0: Cortex-M has no SIMD for Eigen to vectorise, and the stack
# and max_align_t are 8-byte aligned, so 16-byte aligned fixed-size Eigen members would trip
# Eigen's unaligned-array assertion (e.g. inside placement-new'd storage).
set(_common "${CANOPY_ARM_CPU_FLAGS} -ffunction-sections -fdata-sections -fno-common \
-imacros ${CMAKE_CURRENT_LIST_DIR}/arm-none-eabi-stdint.h -DEIGEN_MAX_STATIC_ALIGN_BYTES=0")
set(CMAKE_C_FLAGS_INIT "${_common}")
set(CMAKE_CXX_FLAGS_INIT
    "${_common} -fno-exceptions -fno-rtti -fno-threadsafe-statics -fno-use-cxa-atexit")
set(CMAKE_ASM_FLAGS_INIT "${CANOPY_ARM_CPU_FLAGS}")
set(CMAKE_EXE_LINKER_FLAGS_INIT
    "${CANOPY_ARM_CPU_FLAGS} --specs=nano.specs -Wl,--gc-sections -Wl,--print-memory-usage")

# Every build type optimises for size; RelWithDebInfo keeps symbols for gdb/openocd. Cached
# here so CMake's -O2/-O3 defaults for the GNU compiler do not come after (and override) -Os.
foreach(_lang C CXX ASM)
  set(CMAKE_${_lang}_FLAGS_RELEASE "-Os -DNDEBUG" CACHE STRING "")
  set(CMAKE_${_lang}_FLAGS_RELWITHDEBINFO "-Os -g" CACHE STRING "")
  set(CMAKE_${_lang}_FLAGS_MINSIZEREL "-Os -DNDEBUG" CACHE STRING "")
  set(CMAKE_${_lang}_FLAGS_DEBUG "-Og -g" CACHE STRING "")
endforeach()

set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
