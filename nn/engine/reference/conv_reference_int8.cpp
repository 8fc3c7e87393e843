// TFLite Micro reference_integer_ops::ConvPerChannel, valid padding, stride 1, 3x3.
#include "nn/engine/fixed_point.hpp"
#include "nn/engine/reference/reference_ops.hpp"

namespace canopy::nn::ref {

void conv_reference_int8(const RequantParams& q, Shape3 in_shape, const int8_t* in, int cout,
                         const int8_t* weight, const int32_t* bias, int8_t* out) {
  const int oh = in_shape.h - (kKernelSize - 1);
  const int ow = in_shape.w - (kKernelSize - 1);
  const int cin = in_shape.c;
  for (int y = 0; y < oh; ++y) {
    for (int x = 0; x < ow; ++x) {
      for (int o = 0; o < cout; ++o) {
        int32_t acc = 0;
        for (int ky = 0; ky < kKernelSize; ++ky) {
          for (int kx = 0; kx < kKernelSize; ++kx) {
            for (int i = 0; i < cin; ++i) {
              const int32_t xv = in[(static_cast<int64_t>(y + ky) * in_shape.w + (x + kx)) * cin + i];
              const int32_t wv = weight[((static_cast<int64_t>(o) * kKernelSize + ky) * kKernelSize + kx) * cin + i];
              acc += wv * (xv - q.input_zp);
            }
          }
        }
        acc += bias[o];
        out[(static_cast<int64_t>(y) * ow + x) * cout + o] =
            fx::requantize(acc, q.multiplier[o], q.shift[o], q.output_zp, q.act_min, q.act_max);
      }
    }
  }
}

}  // namespace canopy::nn::ref
