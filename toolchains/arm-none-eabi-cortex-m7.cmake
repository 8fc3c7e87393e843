# arm-none-eabi GCC 12 for Cortex-M7 with the double-precision FPU (STM32F7/H7 class boards).
# Same flags as the Cortex-M4F file otherwise. QEMU's generic M7 machine: -M mps2-an500.
set(CANOPY_ARM_CPU_FLAGS "-mcpu=cortex-m7 -mthumb -mfpu=fpv5-d16 -mfloat-abi=hard")
include(${CMAKE_CURRENT_LIST_DIR}/arm-none-eabi-cortex-m4f.cmake)
