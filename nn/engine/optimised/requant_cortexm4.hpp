// Requantisation for the Cortex-M4 kernels (internal to nn/engine): fx::requantize's result,
// bit for bit, in 32-bit operations plus one SMULL (fx::rdpot builds its mask with a 64-bit
// shift, which costs a branchy sequence on a 32-bit core).
#pragma once

#include <cstdint>

#include "nn/engine/optimised/optimised_ops.hpp"

namespace canopy::nn::opt {

// acc -> int8 with q's zero point and clamp. `multiplier` in [0, 2^31) (quantize_multiplier()
// never yields INT32_MIN, so SRDHM's one saturating case cannot occur), `shift` in [-31, 30].
inline int8_t requant_m4(int32_t acc, int32_t multiplier, int32_t shift, const Requant& q) {
  const int left = shift > 0 ? shift : 0;
  const int right = shift > 0 ? 0 : -shift;
  const auto x = static_cast<int32_t>(static_cast<uint32_t>(acc) << left);
  const int64_t ab = int64_t{x} * int64_t{multiplier};
  const auto h = static_cast<int32_t>((ab + (int64_t{1} << 30)) >> 31);
  const uint32_t mask = (1u << right) - 1u;
  const auto remainder = static_cast<int32_t>(static_cast<uint32_t>(h) & mask);
  const auto threshold = static_cast<int32_t>((mask >> 1) + (static_cast<uint32_t>(h) >> 31));
  // The zero point is added modulo 2^32, as fx::requantize adds it (a saturated product plus a
  // negative zero point wraps on the core's ADD; in C++ it must not be signed overflow).
  int32_t v = static_cast<int32_t>(
      static_cast<uint32_t>((h >> right) + (remainder > threshold ? 1 : 0)) +
      static_cast<uint32_t>(q.output_zp));
  v = v < q.act_min ? q.act_min : v;
  v = v > q.act_max ? q.act_max : v;
  return static_cast<int8_t>(v);
}

}  // namespace canopy::nn::opt
