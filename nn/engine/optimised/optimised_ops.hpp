// Optimised int8 kernels (internal to nn/engine): im2col + GEMM conv fused with ReLU and the
// 2x2 max-pool, and GEMV dense layers. x86 builds with AVX2 use vpmovsxbw + vpmaddwd (exact
// int16 x int16 -> int32, no saturation); other targets use the portable loops. Both give the
// bytes of the reference kernels. No allocation: callers pass scratch from the arena.
#pragma once

#include <cstdint>

#include "nn/model/model.hpp"

namespace canopy::nn::opt {

// "avx2" or "portable".
const char* kernel_name();

// dst[i] = src[i] - zp as int16, i < n.
void widen_sub_int8(const int8_t* src, int n, int32_t zp, int16_t* dst);

// Requantisation of one layer (per-channel multipliers, fused ReLU clamp).
struct Requant {
  const int32_t* bias;
  const int32_t* multiplier;
  const int32_t* shift;
  int32_t output_zp;
  int32_t act_min;
  int32_t act_max;
};

// Pooled output row `r` of conv3x3 (valid) + ReLU + maxpool2x2: computes conv rows 2r, 2r+1
// (only the 2*floor(W/2) columns the pool reads) into `rows` (2 * conv_w * cout int8) via an
// int16 im2col row in `col` (conv_w * padded_depth int16) and writes out row r.
// Returns the MACs done.
int64_t conv_pool_row_optimised_int8(Shape3 in_shape, const int8_t* in, int32_t input_zp,
                                     int cout, const int8_t* weight, const Requant& q, int r,
                                     int16_t* col, int8_t* rows, int8_t* out);

// Dense outputs [o_begin, o_end) of y = requant(W x + b) with x already widened (x - zp).
int64_t fully_connected_optimised_int8(const int16_t* x, int depth, const int8_t* weight,
                                       const Requant& q, int o_begin, int o_end, int8_t* out);
// Head accumulators acc[o] = bias[o] + sum_k w[o][k] * x[k], o < n.
int64_t head_optimised_int8(const int16_t* x, int depth, const int8_t* weight,
                            const int32_t* bias, int n, int32_t* acc);

}  // namespace canopy::nn::opt
