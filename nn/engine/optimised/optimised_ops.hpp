// Optimised int8 kernels (internal to nn/engine): im2col + GEMM conv fused with ReLU and the
// 2x2 max-pool, and GEMV dense layers. Two families share these signatures, picked by the
// build (nn/engine/CMakeLists.txt): `*_optimised_int8.cpp` (AVX2 on x86 with vpmovsxbw +
// vpmaddwd, portable loops elsewhere) and `*_cortexm4_int8.cpp` (Armv7E-M DSP: SXTB16 + SMLAD,
// 2x2 pool windows as register blocks). All give the bytes of the reference kernels. No
// allocation: callers pass scratch from the arena (plan.hpp).
#pragma once

#include <cstddef>
#include <cstdint>

#include "nn/engine/plan.hpp"
#include "nn/model/model.hpp"

namespace canopy::nn::opt {

// "avx2", "portable" or "cortex-m4".
const char* kernel_name();

// The dense kernels' input: src[i] - zp as int16, i < n, in the family's order (natural for
// `optimised`; `cortexm4` stores each group of 4 as lanes (0, 2), (1, 3)).
void widen_sub_int8(const int8_t* src, int n, int32_t zp, int16_t* dst);
// How a sliced job splits the family's non-MAC work (AVX2 / portable: not at all; Cortex-M4:
// so no unit is longer than a conv part). widen_part_elements(): elements of a dense input
// widened per unit (a multiple of 4; 0: the whole input in one unit).
// input_rows_per_unit(): frame rows quantised per step() unit (0: start() quantises it all).
int widen_part_elements();
int input_rows_per_unit();

// Requantisation of one layer (per-channel multipliers, fused ReLU clamp).
struct Requant {
  const int32_t* bias;
  const int32_t* multiplier;
  const int32_t* shift;
  int32_t output_zp;
  int32_t act_min;
  int32_t act_max;
};

// Pooled output row `r` of conv3x3 (valid) + ReLU + maxpool2x2 for layer `s` (conv rows 2r,
// 2r+1, only the 2*floor(W/2) columns the pool reads), in conv_row_parts(s) parts so a sliced
// job can stop inside a row. Runs parts [part, part + count) of the row (count >= 1, all in
// the row). The family decides what a part is (AVX2 / portable: the whole row; Cortex-M4:
// im2col of a block of windows, or a block of windows of one output-channel pair); later
// parts read what earlier ones left in `scratch` (conv_scratch_bytes(s) bytes,
// kArenaAlignment-aligned), so run a row's parts in order with nothing else writing scratch
// in between. Returns the MACs done.
int conv_row_parts(const LayerSpec& s);
// MACs of the largest part of one of layer s's rows.
int64_t conv_part_macs(const LayerSpec& s);
int64_t conv_pool_row_optimised_int8(const LayerSpec& s, const int8_t* in, int32_t input_zp,
                                     const int8_t* weight, const Requant& q, int r, int part,
                                     int count, std::byte* scratch, int8_t* out);

// Dense outputs [o_begin, o_end) of y = requant(W x + b) with x already widened (x - zp).
int64_t fully_connected_optimised_int8(const int16_t* x, int depth, const int8_t* weight,
                                       const Requant& q, int o_begin, int o_end, int8_t* out);
// Head accumulators acc[o] = bias[o] + sum_k w[o][k] * x[k], o < n.
int64_t head_optimised_int8(const int16_t* x, int depth, const int8_t* weight,
                            const int32_t* bias, int n, int32_t* acc);

}  // namespace canopy::nn::opt
