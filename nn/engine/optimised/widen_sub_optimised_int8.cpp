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

// A host's slices are large (SITL: 250,000 MACs), and its timing must not change: one unit each.
int widen_part_elements() { return 0; }
int input_rows_per_unit() { return 0; }

}  // namespace canopy::nn::opt
