// Dense layers for the Armv7E-M DSP extension (Cortex-M4): GEMV over the input widened by
// widen_sub_int8() (each group of 4 as pairs (0, 2), (1, 3)); each weight word is split by
// SXTB16 into the same pairs, so one LDR + 2 SXTB16 + 2 SMLAD do 4 MACs of a row, and 4 rows
// share each input load. Depth not a multiple of 4: the tail is stored and summed in order.
// widen_sub_int8() is in widen_sub_cortexm4_int8.cpp.
#include <cstring>

#include "nn/engine/optimised/dsp.hpp"
#include "nn/engine/optimised/optimised_ops.hpp"
#include "nn/engine/optimised/requant_cortexm4.hpp"

namespace canopy::nn::opt {
namespace {
constexpr int kRowBlock = 4;
constexpr int kGroup = 4;

inline uint32_t load_word(const void* p) {
  uint32_t v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

inline int32_t dot_tail(const int8_t* w, const int16_t* x, int k0, int depth) {
  int32_t s = 0;
  for (int k = k0; k < depth; ++k) s += int32_t{w[k]} * int32_t{x[k]};
  return s;
}

void gemv(const int16_t* x, int depth, const int8_t* weight, int o_begin, int o_end, int32_t* acc) {
  const int d4 = depth / kGroup * kGroup;
  int o = o_begin;
  for (; o + kRowBlock <= o_end; o += kRowBlock) {
    const int8_t* w0 = weight + static_cast<int64_t>(o) * depth;
    const int8_t* w1 = w0 + depth;
    const int8_t* w2 = w1 + depth;
    const int8_t* w3 = w2 + depth;
    int32_t a0 = 0, a1 = 0, a2 = 0, a3 = 0;
    for (int k = 0; k < d4; k += kGroup) {
      const uint32_t xa = load_word(x + k);
      const uint32_t xb = load_word(x + k + 2);
      uint32_t v = load_word(w0 + k);
      a0 = dsp::smlad(dsp::sxtb16(v), xa, a0);
      a0 = dsp::smlad(dsp::sxtb16_ror8(v), xb, a0);
      v = load_word(w1 + k);
      a1 = dsp::smlad(dsp::sxtb16(v), xa, a1);
      a1 = dsp::smlad(dsp::sxtb16_ror8(v), xb, a1);
      v = load_word(w2 + k);
      a2 = dsp::smlad(dsp::sxtb16(v), xa, a2);
      a2 = dsp::smlad(dsp::sxtb16_ror8(v), xb, a2);
      v = load_word(w3 + k);
      a3 = dsp::smlad(dsp::sxtb16(v), xa, a3);
      a3 = dsp::smlad(dsp::sxtb16_ror8(v), xb, a3);
    }
    acc[o - o_begin] = a0 + dot_tail(w0, x, d4, depth);
    acc[o - o_begin + 1] = a1 + dot_tail(w1, x, d4, depth);
    acc[o - o_begin + 2] = a2 + dot_tail(w2, x, d4, depth);
    acc[o - o_begin + 3] = a3 + dot_tail(w3, x, d4, depth);
  }
  for (; o < o_end; ++o) {
    const int8_t* w = weight + static_cast<int64_t>(o) * depth;
    int32_t a = 0;
    for (int k = 0; k < d4; k += kGroup) {
      const uint32_t v = load_word(w + k);
      a = dsp::smlad(dsp::sxtb16(v), load_word(x + k), a);
      a = dsp::smlad(dsp::sxtb16_ror8(v), load_word(x + k + 2), a);
    }
    acc[o - o_begin] = a + dot_tail(w, x, d4, depth);
  }
}
}  // namespace

int64_t fully_connected_optimised_int8(const int16_t* x, int depth, const int8_t* weight,
                                       const Requant& q, int o_begin, int o_end, int8_t* out) {
  constexpr int kMaxBlock = 64;
  int32_t acc[kMaxBlock];
  for (int b = o_begin; b < o_end; b += kMaxBlock) {
    const int e = (b + kMaxBlock < o_end) ? b + kMaxBlock : o_end;
    gemv(x, depth, weight, b, e, acc);
    for (int o = b; o < e; ++o) {
      out[o] = requant_m4(acc[o - b] + q.bias[o], q.multiplier[o], q.shift[o], q);
    }
  }
  return static_cast<int64_t>(o_end - o_begin) * depth;
}

int64_t head_optimised_int8(const int16_t* x, int depth, const int8_t* weight,
                            const int32_t* bias, int n, int32_t* acc) {
  gemv(x, depth, weight, 0, n, acc);
  for (int o = 0; o < n; ++o) acc[o] += bias[o];
  return static_cast<int64_t>(n) * depth;
}

}  // namespace canopy::nn::opt
