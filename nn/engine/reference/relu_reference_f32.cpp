#include "nn/engine/reference/reference_ops.hpp"

namespace canopy::nn::ref {

void relu_reference_f32(float* data, int64_t count) {
  for (int64_t i = 0; i < count; ++i) data[i] = data[i] > 0.0f ? data[i] : 0.0f;
}

}  // namespace canopy::nn::ref
