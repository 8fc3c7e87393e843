// Regression heads: int32 accumulators only; the engine dequantises with s_in * s_w[c].
#include "nn/engine/reference/reference_ops.hpp"

namespace canopy::nn::ref {

void head_reference_int8(int32_t input_zp, int in_features, const int8_t* in, int out_features,
                         const int8_t* weight, const int32_t* bias, int32_t* acc) {
  for (int o = 0; o < out_features; ++o) {
    int32_t a = 0;
    const int8_t* w = weight + static_cast<int64_t>(o) * in_features;
    for (int i = 0; i < in_features; ++i) a += int32_t{w[i]} * (int32_t{in[i]} - input_zp);
    acc[o] = a + bias[o];
  }
}

}  // namespace canopy::nn::ref
