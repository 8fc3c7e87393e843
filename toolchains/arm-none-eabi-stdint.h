/* Included first in every arm-none-eabi translation unit (-imacros, see the toolchain file).
 * arm-none-eabi GCC defines int32_t as `long`, unlike every other target the portable core
 * builds for (x86-64, aarch64: `int`), so printf("%u", uint32_t) would be a format error only
 * here. Making the 32-bit types `int` on this target too (as Zephyr's zephyr_stdint.h does)
 * keeps one set of format strings warning-free everywhere. Same size and ABI. */
#undef __INT32_TYPE__
#undef __UINT32_TYPE__
#undef __INT_LEAST32_TYPE__
#undef __UINT_LEAST32_TYPE__
#define __INT32_TYPE__ int
#define __UINT32_TYPE__ unsigned int
#define __INT_LEAST32_TYPE__ __INT32_TYPE__
#define __UINT_LEAST32_TYPE__ __UINT32_TYPE__
