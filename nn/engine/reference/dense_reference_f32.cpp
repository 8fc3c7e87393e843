#include "nn/engine/reference/reference_ops.hpp"

namespace canopy::nn::ref {

void dense_reference_f32(int in_features, const float* in, int out_features, const float* weight,
                         const float* bias, float* out) {
  for (int o = 0; o < out_features; ++o) {
    float acc = bias[o];
    const float* w = weight + static_cast<int64_t>(o) * in_features;
    for (int i = 0; i < in_features; ++i) acc += w[i] * in[i];
    out[o] = acc;
  }
}

}  // namespace canopy::nn::ref
