// TFLite Micro reference_integer_ops::FullyConnected with per-channel weight scales.
#include "nn/engine/fixed_point.hpp"
#include "nn/engine/reference/reference_ops.hpp"

namespace canopy::nn::ref {

void fully_connected_reference_int8(const RequantParams& q, int in_features, const int8_t* in,
                                    int out_features, const int8_t* weight, const int32_t* bias,
                                    int8_t* out) {
  for (int o = 0; o < out_features; ++o) {
    int32_t acc = 0;
    const int8_t* w = weight + static_cast<int64_t>(o) * in_features;
    for (int i = 0; i < in_features; ++i) acc += int32_t{w[i]} * (int32_t{in[i]} - q.input_zp);
    acc += bias[o];
    out[o] = fx::requantize(acc, q.multiplier[o], q.shift[o], q.output_zp, q.act_min, q.act_max);
  }
}

}  // namespace canopy::nn::ref
