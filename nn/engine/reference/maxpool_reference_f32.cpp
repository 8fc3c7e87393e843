#include "nn/engine/reference/reference_ops.hpp"

namespace canopy::nn::ref {

void maxpool_reference_f32(Shape3 in_shape, const float* in, float* out) {
  const int oh = in_shape.h / kPoolSize;
  const int ow = in_shape.w / kPoolSize;
  const int c = in_shape.c;
  for (int y = 0; y < oh; ++y) {
    for (int x = 0; x < ow; ++x) {
      for (int ch = 0; ch < c; ++ch) {
        float m = in[(static_cast<int64_t>(kPoolSize * y) * in_shape.w + kPoolSize * x) * c + ch];
        for (int dy = 0; dy < kPoolSize; ++dy) {
          for (int dx = 0; dx < kPoolSize; ++dx) {
            const float v =
                in[(static_cast<int64_t>(kPoolSize * y + dy) * in_shape.w + (kPoolSize * x + dx)) * c + ch];
            m = v > m ? v : m;
          }
        }
        out[(static_cast<int64_t>(y) * ow + x) * c + ch] = m;
      }
    }
  }
}

}  // namespace canopy::nn::ref
