// Dot-product micro-kernels for the optimised int8 path (internal). sum_k w[k] * x[k] with
// w int8 (weights) and x int16 (activation minus zero point), exact int32 arithmetic.
#pragma once

#include <cstdint>

#if defined(__AVX2__)
#include <immintrin.h>
#endif

namespace canopy::nn::opt {

inline constexpr int kChunk = 16;  // int16 lanes per ymm

// dst[i] = src[i] - zp as int16 (vector chunks of 16 on AVX2, scalar tail).
inline void widen_sub(const int8_t* src, int n, int32_t zp, int16_t* dst) {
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

inline int32_t dot_tail(const int8_t* w, const int16_t* x, int k0, int depth) {
  int32_t s = 0;
  for (int k = k0; k < depth; ++k) s += int32_t{w[k]} * int32_t{x[k]};
  return s;
}

#if defined(__AVX2__)
inline __m256i widen_w(const int8_t* w) {
  return _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(w)));
}
inline __m256i load_x(const int16_t* x) {
  return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(x));
}
// Eight accumulators -> one vector of their eight horizontal sums, in order.
inline __m256i reduce8(const __m256i a[8]) {
  const __m256i h0 = _mm256_hadd_epi32(a[0], a[1]);
  const __m256i h1 = _mm256_hadd_epi32(a[2], a[3]);
  const __m256i h2 = _mm256_hadd_epi32(a[4], a[5]);
  const __m256i h3 = _mm256_hadd_epi32(a[6], a[7]);
  const __m256i g0 = _mm256_hadd_epi32(h0, h1);
  const __m256i g1 = _mm256_hadd_epi32(h2, h3);
  return _mm256_add_epi32(_mm256_permute2x128_si256(g0, g1, 0x20),
                          _mm256_permute2x128_si256(g0, g1, 0x31));
}
// Four accumulators -> their four horizontal sums.
inline __m128i reduce4(__m256i a0, __m256i a1, __m256i a2, __m256i a3) {
  const __m256i g = _mm256_hadd_epi32(_mm256_hadd_epi32(a0, a1), _mm256_hadd_epi32(a2, a3));
  return _mm_add_epi32(_mm256_castsi256_si128(g), _mm256_extracti128_si256(g, 1));
}
inline int32_t reduce1(__m256i a) {
  const __m128i s = _mm_add_epi32(_mm256_castsi256_si128(a), _mm256_extracti128_si256(a, 1));
  const __m128i t = _mm_hadd_epi32(s, s);
  return _mm_cvtsi128_si32(_mm_hadd_epi32(t, t));
}

// Lanes [v[0], v[1]] repeated four times (per-channel parameters of a channel pair).
inline __m256i pair(const int32_t* v) {
  int64_t two;
  __builtin_memcpy(&two, v, sizeof two);
  return _mm256_set1_epi64x(two);
}

// Eight lanes of fx::requantize (SRDHM + RDPOT double rounding, zero point, clamp), bit for bit.
inline __m256i requant8(__m256i acc, __m256i bias, __m256i mult, __m256i shift, int32_t zp,
                        int32_t lo, int32_t hi) {
  const __m256i zero = _mm256_setzero_si256();
  const __m256i one = _mm256_set1_epi32(1);
  const __m256i left = _mm256_max_epi32(shift, zero);
  const __m256i right = _mm256_max_epi32(_mm256_sub_epi32(zero, shift), zero);
  const __m256i x = _mm256_sllv_epi32(_mm256_add_epi32(acc, bias), left);  // wraps like x << s
  // SRDHM: 64-bit products of even and odd lanes, + 2^30, bits 31..62 (fit in int32).
  const __m256i nudge = _mm256_set1_epi64x(int64_t{1} << 30);
  const __m256i pe = _mm256_add_epi64(_mm256_mul_epi32(x, mult), nudge);
  const __m256i po = _mm256_add_epi64(
      _mm256_mul_epi32(_mm256_srli_epi64(x, 32), _mm256_srli_epi64(mult, 32)), nudge);
  __m256i h = _mm256_blend_epi32(_mm256_srli_epi64(pe, 31), _mm256_slli_epi64(_mm256_srli_epi64(po, 31), 32), 0xAA);
  const __m256i int_min = _mm256_set1_epi32(INT32_MIN);
  const __m256i sat = _mm256_and_si256(_mm256_cmpeq_epi32(x, int_min), _mm256_cmpeq_epi32(mult, int_min));
  h = _mm256_blendv_epi8(h, _mm256_set1_epi32(INT32_MAX), sat);
  // RDPOT by `right`: (h >> e) + (remainder > (mask >> 1) + (h < 0)).
  const __m256i mask = _mm256_sub_epi32(_mm256_sllv_epi32(one, right), one);
  const __m256i rem = _mm256_and_si256(h, mask);
  const __m256i thr = _mm256_add_epi32(_mm256_srli_epi32(mask, 1), _mm256_and_si256(_mm256_cmpgt_epi32(zero, h), one));
  __m256i r = _mm256_sub_epi32(_mm256_srav_epi32(h, right), _mm256_cmpgt_epi32(rem, thr));
  r = _mm256_add_epi32(r, _mm256_set1_epi32(zp));
  r = _mm256_max_epi32(r, _mm256_set1_epi32(lo));
  return _mm256_min_epi32(r, _mm256_set1_epi32(hi));
}

// 4 pixels x 2 channels: lane p * 2 + c = sum_k w_c[k] * x_p[k]. Always inlined: the conv GEMM
// calls it once per 8 outputs (a call per block cost ~5 % of an f405 inference).
[[gnu::always_inline]] inline __m256i dot_4x2_sums(const int8_t* w0, const int8_t* w1, const int16_t* x0,
                            const int16_t* x1, const int16_t* x2, const int16_t* x3, int depth) {
  __m256i a0 = _mm256_setzero_si256();
  __m256i a1 = a0, a2 = a0, a3 = a0, a4 = a0, a5 = a0, a6 = a0, a7 = a0;
  const int k16 = depth / kChunk * kChunk;
  for (int k = 0; k < k16; k += kChunk) {
    const __m256i wa = widen_w(w0 + k);
    const __m256i wb = widen_w(w1 + k);
    const __m256i v0 = load_x(x0 + k);
    const __m256i v1 = load_x(x1 + k);
    const __m256i v2 = load_x(x2 + k);
    const __m256i v3 = load_x(x3 + k);
    a0 = _mm256_add_epi32(a0, _mm256_madd_epi16(v0, wa));
    a1 = _mm256_add_epi32(a1, _mm256_madd_epi16(v0, wb));
    a2 = _mm256_add_epi32(a2, _mm256_madd_epi16(v1, wa));
    a3 = _mm256_add_epi32(a3, _mm256_madd_epi16(v1, wb));
    a4 = _mm256_add_epi32(a4, _mm256_madd_epi16(v2, wa));
    a5 = _mm256_add_epi32(a5, _mm256_madd_epi16(v2, wb));
    a6 = _mm256_add_epi32(a6, _mm256_madd_epi16(v3, wa));
    a7 = _mm256_add_epi32(a7, _mm256_madd_epi16(v3, wb));
  }
  const __m256i g0 = _mm256_hadd_epi32(_mm256_hadd_epi32(a0, a1), _mm256_hadd_epi32(a2, a3));
  const __m256i g1 = _mm256_hadd_epi32(_mm256_hadd_epi32(a4, a5), _mm256_hadd_epi32(a6, a7));
  __m256i s = _mm256_add_epi32(_mm256_permute2x128_si256(g0, g1, 0x20),
                               _mm256_permute2x128_si256(g0, g1, 0x31));
  if (k16 < depth) {
    alignas(32) int32_t t[8];
    const int16_t* xs[4] = {x0, x1, x2, x3};
    for (int p = 0; p < 4; ++p) {
      t[p * 2] = dot_tail(w0, xs[p], k16, depth);
      t[p * 2 + 1] = dot_tail(w1, xs[p], k16, depth);
    }
    s = _mm256_add_epi32(s, _mm256_load_si256(reinterpret_cast<const __m256i*>(t)));
  }
  return s;
}

// 4 pixels x 2 channels: out[p * 2 + c] = sum_k w_c[k] * x_p[k].
inline void dot_4x2(const int8_t* w0, const int8_t* w1, const int16_t* x0, const int16_t* x1,
                    const int16_t* x2, const int16_t* x3, int depth, int32_t out[8]) {
  __m256i acc[8];
  for (auto& a : acc) a = _mm256_setzero_si256();
  const int k16 = depth / kChunk * kChunk;
  for (int k = 0; k < k16; k += kChunk) {
    const __m256i wa = widen_w(w0 + k);
    const __m256i wb = widen_w(w1 + k);
    __m256i x = load_x(x0 + k);
    acc[0] = _mm256_add_epi32(acc[0], _mm256_madd_epi16(x, wa));
    acc[1] = _mm256_add_epi32(acc[1], _mm256_madd_epi16(x, wb));
    x = load_x(x1 + k);
    acc[2] = _mm256_add_epi32(acc[2], _mm256_madd_epi16(x, wa));
    acc[3] = _mm256_add_epi32(acc[3], _mm256_madd_epi16(x, wb));
    x = load_x(x2 + k);
    acc[4] = _mm256_add_epi32(acc[4], _mm256_madd_epi16(x, wa));
    acc[5] = _mm256_add_epi32(acc[5], _mm256_madd_epi16(x, wb));
    x = load_x(x3 + k);
    acc[6] = _mm256_add_epi32(acc[6], _mm256_madd_epi16(x, wa));
    acc[7] = _mm256_add_epi32(acc[7], _mm256_madd_epi16(x, wb));
  }
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(out), reduce8(acc));
  if (k16 < depth) {
    const int16_t* xs[4] = {x0, x1, x2, x3};
    for (int p = 0; p < 4; ++p) {
      out[p * 2] += dot_tail(w0, xs[p], k16, depth);
      out[p * 2 + 1] += dot_tail(w1, xs[p], k16, depth);
    }
  }
}

// 1 input x 4 weight rows: out[c] = sum_k w_c[k] * x[k].
inline void dot_1x4(const int8_t* w0, const int8_t* w1, const int8_t* w2, const int8_t* w3,
                    const int16_t* x, int depth, int32_t out[4]) {
  __m256i a0 = _mm256_setzero_si256();
  __m256i a1 = a0;
  __m256i a2 = a0;
  __m256i a3 = a0;
  const int k16 = depth / kChunk * kChunk;
  for (int k = 0; k < k16; k += kChunk) {
    const __m256i xv = load_x(x + k);
    a0 = _mm256_add_epi32(a0, _mm256_madd_epi16(xv, widen_w(w0 + k)));
    a1 = _mm256_add_epi32(a1, _mm256_madd_epi16(xv, widen_w(w1 + k)));
    a2 = _mm256_add_epi32(a2, _mm256_madd_epi16(xv, widen_w(w2 + k)));
    a3 = _mm256_add_epi32(a3, _mm256_madd_epi16(xv, widen_w(w3 + k)));
  }
  _mm_storeu_si128(reinterpret_cast<__m128i*>(out), reduce4(a0, a1, a2, a3));
  if (k16 < depth) {
    out[0] += dot_tail(w0, x, k16, depth);
    out[1] += dot_tail(w1, x, k16, depth);
    out[2] += dot_tail(w2, x, k16, depth);
    out[3] += dot_tail(w3, x, k16, depth);
  }
}

inline int32_t dot_1x1(const int8_t* w, const int16_t* x, int depth) {
  __m256i a = _mm256_setzero_si256();
  const int k16 = depth / kChunk * kChunk;
  for (int k = 0; k < k16; k += kChunk) {
    a = _mm256_add_epi32(a, _mm256_madd_epi16(load_x(x + k), widen_w(w + k)));
  }
  return reduce1(a) + dot_tail(w, x, k16, depth);
}
#else
// Portable kernels: one pass over k with the block's operands loaded once per k (register
// blocking, 6 loads per 8 MACs), the shape a Cortex-M4 compiler turns into MLA/SMLABB chains.
inline void dot_4x2(const int8_t* w0, const int8_t* w1, const int16_t* x0, const int16_t* x1,
                    const int16_t* x2, const int16_t* x3, int depth, int32_t out[8]) {
  int32_t a0 = 0, a1 = 0, a2 = 0, a3 = 0, a4 = 0, a5 = 0, a6 = 0, a7 = 0;
  for (int k = 0; k < depth; ++k) {
    const int32_t wa = w0[k];
    const int32_t wb = w1[k];
    const int32_t v0 = x0[k];
    const int32_t v1 = x1[k];
    const int32_t v2 = x2[k];
    const int32_t v3 = x3[k];
    a0 += wa * v0;
    a1 += wb * v0;
    a2 += wa * v1;
    a3 += wb * v1;
    a4 += wa * v2;
    a5 += wb * v2;
    a6 += wa * v3;
    a7 += wb * v3;
  }
  out[0] = a0;
  out[1] = a1;
  out[2] = a2;
  out[3] = a3;
  out[4] = a4;
  out[5] = a5;
  out[6] = a6;
  out[7] = a7;
}
inline void dot_1x4(const int8_t* w0, const int8_t* w1, const int8_t* w2, const int8_t* w3,
                    const int16_t* x, int depth, int32_t out[4]) {
  int32_t a0 = 0, a1 = 0, a2 = 0, a3 = 0;
  for (int k = 0; k < depth; ++k) {
    const int32_t v = x[k];
    a0 += int32_t{w0[k]} * v;
    a1 += int32_t{w1[k]} * v;
    a2 += int32_t{w2[k]} * v;
    a3 += int32_t{w3[k]} * v;
  }
  out[0] = a0;
  out[1] = a1;
  out[2] = a2;
  out[3] = a3;
}
inline int32_t dot_1x1(const int8_t* w, const int16_t* x, int depth) {
  return dot_tail(w, x, 0, depth);
}
#endif

}  // namespace canopy::nn::opt
