# aarch64-linux-gnu GCC 12 (Debian g++-aarch64-linux-gnu) for Linux boards such as a
# Raspberry Pi 4. Programs (unit tests, gtest discovery) run under qemu-aarch64-static
# (Debian qemu-user-static) with the cross sysroot.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)

set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
set(CMAKE_ASM_COMPILER aarch64-linux-gnu-gcc)
set(CANOPY_AARCH64_SYSROOT /usr/aarch64-linux-gnu CACHE PATH "aarch64 runtime libraries")
set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64-static;-L;${CANOPY_AARCH64_SYSROOT})

set(CMAKE_C_FLAGS_INIT "-ffunction-sections -fdata-sections")
set(CMAKE_CXX_FLAGS_INIT "-ffunction-sections -fdata-sections -fno-exceptions -fno-rtti")
set(CMAKE_EXE_LINKER_FLAGS_INIT "-Wl,--gc-sections")
foreach(_lang C CXX)
  set(CMAKE_${_lang}_FLAGS_RELEASE "-Os -DNDEBUG" CACHE STRING "")
  set(CMAKE_${_lang}_FLAGS_RELWITHDEBINFO "-Os -g" CACHE STRING "")
endforeach()

set(CMAKE_FIND_ROOT_PATH ${CANOPY_AARCH64_SYSROOT})
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
