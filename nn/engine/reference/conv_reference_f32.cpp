#include "nn/engine/reference/reference_ops.hpp"

namespace canopy::nn::ref {

void conv_reference_f32(Shape3 in_shape, const float* in, int cout, const float* weight,
                        const float* bias, float* out) {
  const int oh = in_shape.h - (kKernelSize - 1);
  const int ow = in_shape.w - (kKernelSize - 1);
  const int cin = in_shape.c;
  for (int y = 0; y < oh; ++y) {
    for (int x = 0; x < ow; ++x) {
      for (int o = 0; o < cout; ++o) {
        float acc = bias[o];
        for (int ky = 0; ky < kKernelSize; ++ky) {
          for (int kx = 0; kx < kKernelSize; ++kx) {
            for (int i = 0; i < cin; ++i) {
              const float xv = in[(static_cast<int64_t>(y + ky) * in_shape.w + (x + kx)) * cin + i];
              const float wv = weight[((static_cast<int64_t>(o) * kKernelSize + ky) * kKernelSize + kx) * cin + i];
              acc += wv * xv;
            }
          }
        }
        out[(static_cast<int64_t>(y) * ow + x) * cout + o] = acc;
      }
    }
  }
}

}  // namespace canopy::nn::ref
