// Armv7E-M DSP-extension operations used by the Cortex-M4 int8 kernels (internal to
// nn/engine). On a target with __ARM_FEATURE_DSP each helper is one instruction (ACLE
// intrinsics from <arm_acle.h>, inline asm where GCC 12's header has none, e.g. SXTB16 with
// ROR #8); elsewhere an exact C version, so the host builds and tests the same kernels.
// A word holds two int16 lanes: bits 0-15 (lane 0) and 16-31 (lane 1).
#pragma once

#include <cstdint>

#if defined(__ARM_FEATURE_DSP)
#include <arm_acle.h>
#endif

namespace canopy::nn::dsp {

// Bytes 0 and 2 of v, sign-extended to int16 lanes 0 and 1 (SXTB16).
inline uint32_t sxtb16(uint32_t v) {
#if defined(__ARM_FEATURE_DSP)
  return __sxtb16(v);
#else
  const auto b0 = static_cast<uint16_t>(static_cast<int16_t>(static_cast<int8_t>(v & 0xFFu)));
  const auto b2 = static_cast<uint16_t>(static_cast<int16_t>(static_cast<int8_t>((v >> 16) & 0xFFu)));
  return uint32_t{b0} | (uint32_t{b2} << 16);
#endif
}

// Bytes 1 and 3 of v, sign-extended to int16 lanes 0 and 1 (SXTB16 Rd, Rm, ROR #8).
inline uint32_t sxtb16_ror8(uint32_t v) {
#if defined(__ARM_FEATURE_DSP)
  uint32_t r;
  __asm__("sxtb16 %0, %1, ror #8" : "=r"(r) : "r"(v));
  return r;
#else
  return sxtb16((v >> 8) | (v << 24));
#endif
}

// Lane-wise a - b, wrapping (SSUB16; the kernels only subtract where the result fits).
inline uint32_t ssub16(uint32_t a, uint32_t b) {
#if defined(__ARM_FEATURE_DSP)
  return __ssub16(a, b);
#else
  const auto lo = static_cast<uint16_t>((a & 0xFFFFu) - (b & 0xFFFFu));
  const auto hi = static_cast<uint16_t>((a >> 16) - (b >> 16));
  return uint32_t{lo} | (uint32_t{hi} << 16);
#endif
}

// acc + a.lane0 * b.lane0 + a.lane1 * b.lane1, wrapping like the 32-bit adder (SMLAD).
inline int32_t smlad(uint32_t a, uint32_t b, int32_t acc) {
#if defined(__ARM_FEATURE_DSP)
  return __smlad(a, b, acc);
#else
  const auto lane = [](uint32_t v, int i) { return int32_t{static_cast<int16_t>(v >> (16 * i))}; };
  const uint32_t p0 = static_cast<uint32_t>(lane(a, 0) * lane(b, 0));
  const uint32_t p1 = static_cast<uint32_t>(lane(a, 1) * lane(b, 1));
  return static_cast<int32_t>(static_cast<uint32_t>(acc) + p0 + p1);
#endif
}

// Two int16 values in one word (lane 0 = lo).
inline uint32_t pack16(int32_t lo, int32_t hi) {
  return (static_cast<uint32_t>(lo) & 0xFFFFu) | (static_cast<uint32_t>(hi) << 16);
}

}  // namespace canopy::nn::dsp
