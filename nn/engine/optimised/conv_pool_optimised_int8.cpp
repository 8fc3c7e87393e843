// Fused conv3x3 (valid, stride 1) + bias + ReLU (clamp) + maxpool 2x2 for one pooled row:
// im2col into int16 (x - zp), GEMM in 4-pixel x 2-channel blocks, scalar requantisation.
#if defined(__ARM_FEATURE_DSP)
#include <arm_acle.h>
#endif

#include "firmware/base/base.hpp"
#include "nn/engine/fixed_point.hpp"
#include "nn/engine/optimised/dot_kernels.hpp"
#include "nn/engine/optimised/optimised_ops.hpp"
#include "nn/engine/plan.hpp"

namespace canopy::nn::opt {
namespace {

constexpr int kPixelBlock = 4;
constexpr int kChannelBlock = 2;
// Stack copy of zero-padded weight rows for shallow layers (conv1: 16 x 32 bytes).
constexpr int kMaxPaddedWeights = 2048;
#if defined(__AVX2__)
constexpr bool kPadShallowWeights = true;
#else
constexpr bool kPadShallowWeights = false;  // scalar loops gain nothing from padding
#endif

// conv1 (Cin = 3): constant spans of 9 so the compiler unrolls the widening.
void im2col_row_rgb(Shape3 in_shape, const int8_t* in, int y, int pixels, int32_t zp,
                    int depth_pad, int16_t* col) {
  constexpr int kSpan = kKernelSize * kInputChannels;
  constexpr int kDepth = kKernelSize * kSpan;
#if defined(__AVX2__)
  // 16-wide widening of each 9-value span, in ascending order so each store's spill-over is
  // overwritten by the next span (or the next pixel). Entries [27, 32) hold leftovers: the
  // AVX2 path pads conv1's weights with zeros there. Reads up to 7 bytes past a span and
  // writes 2 int16 past the last pixel: the arena plan keeps kIm2colSlackBytes for both.
  (void)kDepth;
  const __m256i z = _mm256_set1_epi16(static_cast<int16_t>(zp));
  for (int x = 0; x < pixels; ++x) {
    int16_t* c = col + static_cast<int64_t>(x) * depth_pad;
    for (int ky = 0; ky < kKernelSize; ++ky) {
      const int8_t* src = in + (static_cast<int64_t>(y + ky) * in_shape.w + x) * kInputChannels;
      const __m256i v = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(src)));
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(c + ky * kSpan), _mm256_sub_epi16(v, z));
    }
  }
#else
  for (int x = 0; x < pixels; ++x) {
    int16_t* c = col + static_cast<int64_t>(x) * depth_pad;
    for (int ky = 0; ky < kKernelSize; ++ky) {
      const int8_t* src = in + (static_cast<int64_t>(y + ky) * in_shape.w + x) * kInputChannels;
      for (int j = 0; j < kSpan; ++j) c[ky * kSpan + j] = static_cast<int16_t>(int32_t{src[j]} - zp);
    }
    for (int k = kDepth; k < depth_pad; ++k) c[k] = 0;
  }
#endif
}

void im2col_row(Shape3 in_shape, const int8_t* in, int y, int pixels, int32_t zp, int depth_pad,
                int16_t* col) {
  if (in_shape.c == kInputChannels && padded_depth(kKernelSize * kKernelSize * kInputChannels) == depth_pad) {
    im2col_row_rgb(in_shape, in, y, pixels, zp, depth_pad, col);
    return;
  }
  const int span = kKernelSize * in_shape.c;  // one kernel row: 3 pixels x Cin, contiguous
  const int depth = kKernelSize * span;
  for (int x = 0; x < pixels; ++x) {
    int16_t* c = col + static_cast<int64_t>(x) * depth_pad;
    for (int ky = 0; ky < kKernelSize; ++ky) {
      const int8_t* src = in + (static_cast<int64_t>(y + ky) * in_shape.w + x) * in_shape.c;
      widen_sub(src, span, zp, c + ky * span);
    }
    for (int k = depth; k < depth_pad; ++k) c[k] = 0;
  }
}

inline int8_t rq(int32_t acc, const Requant& q, int c) {
  return fx::requantize(acc + q.bias[c], q.multiplier[c], q.shift[c], q.output_zp, q.act_min,
                        q.act_max);
}

#if !defined(__AVX2__)
// Portable GEMM (ARM and other non-AVX2 targets): a channel pair's weights are widened once per
// row into int16 pairs, then every k step is two 16x16 dual multiply-accumulates per output
// (SMLAD on Cortex-M4 with the DSP extension, plain C elsewhere; exact either way because
// prepare() bounds every accumulator inside int32).
constexpr int kMaxDepth = 9 * 64;  // 3x3 x Cin <= 64: every preset's conv layers

inline uint32_t load_pair(const int16_t* p) {
  uint32_t v;
  __builtin_memcpy(&v, p, sizeof v);
  return v;
}
inline int32_t dual_mac(uint32_t a, uint32_t b, int32_t acc) {
#if defined(__ARM_FEATURE_DSP)
  return __smlad(static_cast<int32_t>(a), static_cast<int32_t>(b), acc);
#else
  const auto lo = [](uint32_t v) { return int32_t{static_cast<int16_t>(v & 0xFFFFu)}; };
  const auto hi = [](uint32_t v) { return int32_t{static_cast<int16_t>(v >> 16)}; };
  return acc + lo(a) * lo(b) + hi(a) * hi(b);
#endif
}

void widen_row(const int8_t* w, int depth, int depth2, int16_t* dst) {
  for (int k = 0; k < depth; ++k) dst[k] = w[k];
  for (int k = depth; k < depth2; ++k) dst[k] = 0;
}

void gemm_row_portable(const int16_t* col, int pixels, int depth, int depth_pad, const int8_t* w,
                       int cout, const Requant& q, int8_t* out) {
  CANOPY_ASSERT(depth <= kMaxDepth);
  const int depth2 = (depth + 1) / 2 * 2;  // col is zero in [depth, depth_pad)
  alignas(4) int16_t wa[kMaxDepth];
  alignas(4) int16_t wb[kMaxDepth];
  int c = 0;
  for (; c + kChannelBlock <= cout; c += kChannelBlock) {
    widen_row(w + static_cast<int64_t>(c) * depth, depth, depth2, wa);
    widen_row(w + static_cast<int64_t>(c + 1) * depth, depth, depth2, wb);
    int p = 0;
    for (; p + kPixelBlock <= pixels; p += kPixelBlock) {
      const int16_t* x0 = col + static_cast<int64_t>(p) * depth_pad;
      const int16_t* x1 = x0 + depth_pad;
      const int16_t* x2 = x1 + depth_pad;
      const int16_t* x3 = x2 + depth_pad;
      int32_t a0 = 0, a1 = 0, a2 = 0, a3 = 0, a4 = 0, a5 = 0, a6 = 0, a7 = 0;
      for (int k = 0; k < depth2; k += 2) {
        const uint32_t ua = load_pair(wa + k);
        const uint32_t ub = load_pair(wb + k);
        const uint32_t v0 = load_pair(x0 + k);
        const uint32_t v1 = load_pair(x1 + k);
        const uint32_t v2 = load_pair(x2 + k);
        const uint32_t v3 = load_pair(x3 + k);
        a0 = dual_mac(ua, v0, a0);
        a1 = dual_mac(ub, v0, a1);
        a2 = dual_mac(ua, v1, a2);
        a3 = dual_mac(ub, v1, a3);
        a4 = dual_mac(ua, v2, a4);
        a5 = dual_mac(ub, v2, a5);
        a6 = dual_mac(ua, v3, a6);
        a7 = dual_mac(ub, v3, a7);
      }
      const int32_t acc[kPixelBlock * kChannelBlock] = {a0, a1, a2, a3, a4, a5, a6, a7};
      for (int i = 0; i < kPixelBlock; ++i) {
        int8_t* o = out + static_cast<int64_t>(p + i) * cout + c;
        o[0] = rq(acc[i * 2], q, c);
        o[1] = rq(acc[i * 2 + 1], q, c + 1);
      }
    }
    for (; p < pixels; ++p) {
      const int16_t* x = col + static_cast<int64_t>(p) * depth_pad;
      int32_t s0 = 0;
      int32_t s1 = 0;
      for (int k = 0; k < depth2; k += 2) {
        const uint32_t v = load_pair(x + k);
        s0 = dual_mac(load_pair(wa + k), v, s0);
        s1 = dual_mac(load_pair(wb + k), v, s1);
      }
      out[static_cast<int64_t>(p) * cout + c] = rq(s0, q, c);
      out[static_cast<int64_t>(p) * cout + c + 1] = rq(s1, q, c + 1);
    }
  }
  for (; c < cout; ++c) {
    for (int p = 0; p < pixels; ++p) {
      out[static_cast<int64_t>(p) * cout + c] =
          rq(dot_1x1(w + static_cast<int64_t>(c) * depth, col + static_cast<int64_t>(p) * depth_pad, depth), q, c);
    }
  }
}
#endif

#if defined(__AVX2__)
// Low two bytes of v to dst (one pixel's channel pair).
inline void store_pair(int8_t* dst, uint64_t v) {
  const auto two = static_cast<uint16_t>(v);
  __builtin_memcpy(dst, &two, sizeof two);
}

// out[p][c] for p < pixels, c < cout.
void gemm_row(const int16_t* col, int pixels, int depth, int depth_pad, const int8_t* w,
              int cout, const Requant& q, int8_t* out) {
  int p = 0;
  for (; p + kPixelBlock <= pixels; p += kPixelBlock) {
    const int16_t* x0 = col + static_cast<int64_t>(p) * depth_pad;
    const int16_t* x1 = x0 + depth_pad;
    const int16_t* x2 = x1 + depth_pad;
    const int16_t* x3 = x2 + depth_pad;
    int c = 0;
    for (; c + kChannelBlock <= cout; c += kChannelBlock) {
      const int8_t* w0 = w + static_cast<int64_t>(c) * depth;
#if defined(__AVX2__)
      const __m256i sums = dot_4x2_sums(w0, w0 + depth, x0, x1, x2, x3, depth);
      const __m256i v = requant8(sums, pair(q.bias + c), pair(q.multiplier + c), pair(q.shift + c),
                                 q.output_zp, q.act_min, q.act_max);
      // Values are already in [-128, 127]: pack to bytes, lane pairs = one pixel's 2 channels;
      // the 8 bytes in one register, then one 2-byte store per pixel.
      const __m256i b16 = _mm256_packs_epi32(v, v);
      const __m256i b8 = _mm256_packs_epi16(b16, b16);
      const auto lo = static_cast<uint32_t>(_mm_cvtsi128_si32(_mm256_castsi256_si128(b8)));
      const auto hi = static_cast<uint32_t>(_mm_cvtsi128_si32(_mm256_extracti128_si256(b8, 1)));
      const uint64_t bytes = uint64_t{lo} | (uint64_t{hi} << 32);
      int8_t* o = out + static_cast<int64_t>(p) * cout + c;
      store_pair(o, bytes);
      store_pair(o + cout, bytes >> 16);
      store_pair(o + 2 * static_cast<int64_t>(cout), bytes >> 32);
      store_pair(o + 3 * static_cast<int64_t>(cout), bytes >> 48);
#else
      int32_t acc[kPixelBlock * kChannelBlock];
      dot_4x2(w0, w0 + depth, x0, x1, x2, x3, depth, acc);
      for (int i = 0; i < kPixelBlock; ++i) {
        int8_t* o = out + static_cast<int64_t>(p + i) * cout + c;
        o[0] = rq(acc[i * 2], q, c);
        o[1] = rq(acc[i * 2 + 1], q, c + 1);
      }
#endif
    }
    for (; c < cout; ++c) {
      const int8_t* wc = w + static_cast<int64_t>(c) * depth;
      const int16_t* xs[kPixelBlock] = {x0, x1, x2, x3};
      for (int i = 0; i < kPixelBlock; ++i) {
        out[static_cast<int64_t>(p + i) * cout + c] = rq(dot_1x1(wc, xs[i], depth), q, c);
      }
    }
  }
  for (; p < pixels; ++p) {
    const int16_t* x = col + static_cast<int64_t>(p) * depth_pad;
    for (int c = 0; c < cout; ++c) {
      out[static_cast<int64_t>(p) * cout + c] =
          rq(dot_1x1(w + static_cast<int64_t>(c) * depth, x, depth), q, c);
    }
  }
}

#endif  // __AVX2__

}  // namespace

// One part per row: the im2col buffer holds one conv row at a time, so a row is not split.
int conv_row_parts(const LayerSpec&) { return 1; }
int64_t conv_part_macs(const LayerSpec& s) {
  return int64_t{kPoolSize} * (s.out.w * kPoolSize) * s.out_channels * s.depth;
}

int64_t conv_pool_row_optimised_int8(const LayerSpec& s, const int8_t* in, int32_t input_zp,
                                     const int8_t* weight, const Requant& q, int r, int part,
                                     int count, std::byte* scratch, int8_t* out) {
  CANOPY_ASSERT(part == 0 && count == 1);
  const Shape3 in_shape = s.in;
  const int cout = s.out_channels;
  auto* col = reinterpret_cast<int16_t*>(scratch);
  auto* rows = reinterpret_cast<int8_t*>(scratch + conv_rowwise_col_bytes(s));
  const int conv_w = in_shape.w - (kKernelSize - 1);
  const int pool_w = conv_w / kPoolSize;
  const int pixels = pool_w * kPoolSize;  // columns the pool reads
  const int depth = kKernelSize * kKernelSize * in_shape.c;
  const int depth_pad = padded_depth(depth);
  // Depth not a multiple of 16 (conv1: 27): run on zero-padded copies of the weight rows so
  // every dot product is whole vector chunks; the im2col row is zero in [depth, depth_pad), so
  // the extra products are 0 and the sums are unchanged.
  const int8_t* w = weight;
  int gemm_depth = depth;
  int8_t padded[kMaxPaddedWeights];
  if (kPadShallowWeights && depth != depth_pad &&
      static_cast<int64_t>(cout) * depth_pad <= kMaxPaddedWeights) {
    for (int c = 0; c < cout; ++c) {
      int8_t* row = padded + c * depth_pad;
      __builtin_memcpy(row, weight + static_cast<int64_t>(c) * depth, static_cast<std::size_t>(depth));
      for (int k = depth; k < depth_pad; ++k) row[k] = 0;
    }
    w = padded;
    gemm_depth = depth_pad;
  }
  for (int dy = 0; dy < kPoolSize; ++dy) {
    im2col_row(in_shape, in, kPoolSize * r + dy, pixels, input_zp, depth_pad, col);
    int8_t* conv_row = rows + static_cast<int64_t>(dy) * pixels * cout;
#if defined(__AVX2__)
    gemm_row(col, pixels, gemm_depth, depth_pad, w, cout, q, conv_row);
#else
    gemm_row_portable(col, pixels, gemm_depth, depth_pad, w, cout, q, conv_row);
#endif
  }
  const int8_t* r0 = rows;
  const int8_t* r1 = rows + static_cast<int64_t>(pixels) * cout;
  int8_t* o = out + static_cast<int64_t>(r) * pool_w * cout;
  for (int px = 0; px < pool_w; ++px) {
    const int8_t* a = r0 + static_cast<int64_t>(2 * px) * cout;
    const int8_t* b = r1 + static_cast<int64_t>(2 * px) * cout;
    int c0 = 0;
#if defined(__AVX2__)
    constexpr int kBytes = 16;
    for (; c0 + kBytes <= cout; c0 += kBytes) {
      auto ld = [](const int8_t* ptr) { return _mm_loadu_si128(reinterpret_cast<const __m128i*>(ptr)); };
      const __m128i m = _mm_max_epi8(_mm_max_epi8(ld(a + c0), ld(a + c0 + cout)),
                                     _mm_max_epi8(ld(b + c0), ld(b + c0 + cout)));
      _mm_storeu_si128(reinterpret_cast<__m128i*>(o + static_cast<int64_t>(px) * cout + c0), m);
    }
#endif
    for (int c = c0; c < cout; ++c) {
      int8_t m = a[c];
      m = a[c + cout] > m ? a[c + cout] : m;
      m = b[c] > m ? b[c] : m;
      m = b[c + cout] > m ? b[c + cout] : m;
      o[static_cast<int64_t>(px) * cout + c] = m;
    }
  }
  return int64_t{kPoolSize} * pixels * cout * depth;
}

}  // namespace canopy::nn::opt
