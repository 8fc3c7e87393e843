// Reference kernels (internal to nn/engine): plain loops, one op per file, named
// <op>_reference_<dtype>. They are the oracle the optimised kernels are tested against.
// Shapes are HWC; conv weights OHWI; dense weights {out, in}. No allocation.
#pragma once

#include <cstdint>

#include "nn/model/model.hpp"

namespace canopy::nn::ref {

// ---- float32 ----
// Valid 3x3 conv, stride 1, plus bias: out {H-2, W-2, cout}.
void conv_reference_f32(Shape3 in_shape, const float* in, int cout, const float* weight,
                        const float* bias, float* out);
void relu_reference_f32(float* data, int64_t count);
// 2x2 max-pool, stride 2, floor: out {H/2, W/2, C}.
void maxpool_reference_f32(Shape3 in_shape, const float* in, float* out);
// out[o] = bias[o] + sum_i weight[o][i] * in[i].
void dense_reference_f32(int in_features, const float* in, int out_features, const float* weight,
                         const float* bias, float* out);

// ---- int8 (TFLite Micro integer_ops semantics) ----
struct RequantParams {
  int32_t input_zp;            // acc = sum w * (x - input_zp) + bias
  int32_t output_zp;
  const int32_t* multiplier;   // per output channel
  const int32_t* shift;
  int32_t act_min;             // fused ReLU: max(-128, output_zp)
  int32_t act_max;
};
void conv_reference_int8(const RequantParams& q, Shape3 in_shape, const int8_t* in, int cout,
                         const int8_t* weight, const int32_t* bias, int8_t* out);
void maxpool_reference_int8(Shape3 in_shape, const int8_t* in, int8_t* out);
void fully_connected_reference_int8(const RequantParams& q, int in_features, const int8_t* in,
                                    int out_features, const int8_t* weight, const int32_t* bias,
                                    int8_t* out);
// Linear head: int32 accumulators (sum w * (x - input_zp) + bias), no requantisation.
void head_reference_int8(int32_t input_zp, int in_features, const int8_t* in, int out_features,
                         const int8_t* weight, const int32_t* bias, int32_t* acc);

}  // namespace canopy::nn::ref
