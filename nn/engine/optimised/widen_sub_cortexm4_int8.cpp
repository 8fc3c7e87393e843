// The dense kernels' input for the Cortex-M4 family: x - zp as int16, each group of 4 stored
// as the SXTB16 pairs (0, 2), (1, 3) that fully_connected_cortexm4_int8.cpp multiplies with
// the weight words split the same way; a tail (n not a multiple of 4) in order.
#include <cstring>

#include "nn/engine/optimised/dsp.hpp"
#include "nn/engine/optimised/optimised_ops.hpp"

namespace canopy::nn::opt {
namespace {
constexpr int kGroup = 4;
// f405's fc1 input (2,304 elements) in 3 units.
constexpr int kWidenPartElements = 768;
static_assert(kWidenPartElements % kGroup == 0, "parts must keep the groups of 4");
// 8 rows of a 64-wide BGR frame: 1,536 lookups, an eighth of the frame's (docs/nn.md).
constexpr int kInputRowsPerUnit = 8;
inline uint32_t load_word(const int8_t* p) {
  uint32_t v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
}  // namespace

const char* kernel_name() { return "cortex-m4"; }
int widen_part_elements() { return kWidenPartElements; }
int input_rows_per_unit() { return kInputRowsPerUnit; }

void widen_sub_int8(const int8_t* src, int n, int32_t zp, int16_t* dst) {
  const uint32_t zz = dsp::pack16(zp, zp);
  int i = 0;
  for (; i + kGroup <= n; i += kGroup) {
    const uint32_t v = load_word(src + i);
    const uint32_t even = dsp::ssub16(dsp::sxtb16(v), zz);
    const uint32_t odd = dsp::ssub16(dsp::sxtb16_ror8(v), zz);
    std::memcpy(dst + i, &even, sizeof even);
    std::memcpy(dst + i + 2, &odd, sizeof odd);
  }
  for (; i < n; ++i) dst[i] = static_cast<int16_t>(int32_t{src[i]} - zp);
}

}  // namespace canopy::nn::opt
