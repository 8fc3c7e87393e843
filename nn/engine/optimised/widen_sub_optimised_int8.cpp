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

void widen_sub_int8(const int8_t* src, int n, int32_t zp, int16_t* dst) {
  int i = 0;
#if defined(__AVX2__)
  const __m256i z = _mm256_set1_epi16(static_cast<int16_t>(zp));
  for (; i + kChunk <= n; i += kChunk) {
    const __m256i v = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(src + i)));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst + i), _mm256_sub_epi16(v, z));
  }
#endif
  for (; i < n; ++i) dst[i] = static_cast<int16_t>(int32_t{src[i]} - zp);
}

}  // namespace canopy::nn::opt
