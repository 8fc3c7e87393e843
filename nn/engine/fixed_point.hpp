// Inline integer helpers shared by the int8 kernels (internal to nn/engine). Semantics:
// DESIGN §7 = TFLite Micro reference / gemmlowp, bit for bit.
#pragma once

#include <cstdint>

namespace canopy::nn::fx {

inline constexpr int32_t kInt8Min = -128;
inline constexpr int32_t kInt8Max = 127;

// SaturatingRoundingDoublingHighMul: (a*b + 2^30) >> 31 in int64 (ties toward +inf, which is
// gemmlowp's nudge-and-truncate for both signs); the one overflow case saturates.
inline int32_t srdhm(int32_t a, int32_t b) {
  if (a == b && a == INT32_MIN) return INT32_MAX;
  const int64_t ab = int64_t{a} * int64_t{b};
  return static_cast<int32_t>((ab + (int64_t{1} << 30)) >> 31);
}

// RoundingDivideByPOT: divide by 2^e, round half away from zero. e in [0, 31].
inline int32_t rdpot(int32_t x, int e) {
  const int32_t mask = static_cast<int32_t>((int64_t{1} << e) - 1);
  const int32_t remainder = x & mask;
  const int32_t threshold = (mask >> 1) + (x < 0 ? 1 : 0);
  return (x >> e) + (remainder > threshold ? 1 : 0);
}

// MultiplyByQuantizedMultiplier, double rounding. The left shift wraps like x * (1 << s) on
// two's-complement hardware (prepare() rules out inputs where that matters).
inline int32_t mbqm(int32_t x, int32_t multiplier, int32_t shift) {
  const int left = shift > 0 ? shift : 0;
  const int right = shift > 0 ? 0 : -shift;
  const auto shifted = static_cast<int32_t>(static_cast<uint32_t>(x) << left);
  return rdpot(srdhm(shifted, multiplier), right);
}

// acc -> int8 with output zero point and activation clamp (fused ReLU: lo = max(-128, zp)).
inline int8_t requantize(int32_t acc, int32_t multiplier, int32_t shift, int32_t zp_out,
                         int32_t lo, int32_t hi) {
  // Added modulo 2^32 (as the hardware add, and the M4 kernels, do): a saturated mbqm plus a
  // negative zero point must wrap the same way everywhere, not be undefined behaviour.
  int32_t v = static_cast<int32_t>(static_cast<uint32_t>(mbqm(acc, multiplier, shift)) +
                                   static_cast<uint32_t>(zp_out));
  v = v < lo ? lo : v;
  v = v > hi ? hi : v;
  return static_cast<int8_t>(v);
}

}  // namespace canopy::nn::fx
