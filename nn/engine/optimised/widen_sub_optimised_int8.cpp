#include "nn/engine/optimised/dot_kernels.hpp"
#include "nn/engine/optimised/optimised_ops.hpp"

namespace canopy::nn::opt {

const char* kernel_name() {
#if defined(__AVX2__)
  return "avx2";
#else
  return "portable";
#endif
}

void widen_sub_int8(const int8_t* src, int n, int32_t zp, int16_t* dst) { widen_sub(src, n, zp, dst); }

}  // namespace canopy::nn::opt
