// Dense layers for the Armv7E-M DSP extension (Cortex-M4): GEMV over the input widened by
// widen_sub_int8() (each group of 4 as pairs (0, 2), (1, 3)); each weight word is split by
// SXTB16 into the same pairs, so one LDR + 2 SXTB16 + 2 SMLAD do 4 MACs of a row, and 4 rows
// share each input load (dot_4rows: inline asm on the DSP path, 1.4 instructions per MAC). Depth not a multiple of 4: the tail is stored and summed in order.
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

// acc[r] = sum over k < depth4 of w_r[k] * x[k], rows r = 0..3 at w0 + r * depth; depth4 is
// depth rounded down to a multiple of 4 (the caller adds the tail).
#if defined(__ARM_FEATURE_DSP) && defined(__thumb2__)
// One group of 4 inputs for the 4 rows: x pairs (r8, r9), row words r11 (rows 0, 2) and r10
// (rows 1, 3, at +depth), r12 the widened weight pair, r4-r7 the accumulators.
#define CANOPY_M4_ROW(acc, word)                  \
  "sxtb16 r12, " word "\n\t"                      \
  "smlad " acc ", r12, r8, " acc "\n\t"           \
  "sxtb16 r12, " word ", ror #8\n\t"              \
  "smlad " acc ", r12, r9, " acc "\n\t"
#define CANOPY_M4_GROUP                           \
  "ldrd r8, r9, [r0], #8\n\t"                     \
  "ldr r10, [r1, r3]\n\t"                         \
  "ldr r11, [r1], #4\n\t"                         \
  CANOPY_M4_ROW("r4", "r11") CANOPY_M4_ROW("r5", "r10") \
  "ldr r10, [r2, r3]\n\t"                         \
  "ldr r11, [r2], #4\n\t"                         \
  CANOPY_M4_ROW("r6", "r11") CANOPY_M4_ROW("r7", "r10")

// AAPCS: r0 = x, r1 = w0, r2 = depth, r3 = acc. r2 becomes w0 + 2 * depth (rows 2, 3), r3 the
// row stride, lr the end of x; acc is kept on the stack. Groups of 4 inputs, two per loop
// iteration (42 instructions per 32 MACs + 3 of loop control).
[[gnu::naked, gnu::noinline]] void dot_4rows(const int16_t* /*x*/, const int8_t* /*w0*/,
                                            int /*depth*/, int32_t* /*acc*/) {
  __asm__ volatile(
      "push {r3-r11, lr}\n\t"
      "mov r3, r2\n\t"
      "add r2, r1, r3, lsl #1\n\t"
      "bic lr, r3, #3\n\t"
      "add lr, r0, lr, lsl #1\n\t"  // end of x: 2 bytes per input
      "movs r4, #0\n\t"
      "movs r5, #0\n\t"
      "movs r6, #0\n\t"
      "movs r7, #0\n\t"
      "tst r3, #4\n\t"
      "beq 1f\n\t"
      CANOPY_M4_GROUP
      "1:\n\t"
      "cmp r0, lr\n\t"
      "beq 3f\n\t"
      "2:\n\t"
      CANOPY_M4_GROUP CANOPY_M4_GROUP
      "cmp r0, lr\n\t"
      "bne 2b\n\t"
      "3:\n\t"
      "ldr r3, [sp]\n\t"
      "stm r3, {r4-r7}\n\t"
      "pop {r3-r11, pc}\n\t");
}
#undef CANOPY_M4_GROUP
#undef CANOPY_M4_ROW
#else
void dot_4rows(const int16_t* x, const int8_t* w0, int depth, int32_t* acc) {
  const int d4 = depth / kGroup * kGroup;
  for (int r = 0; r < kRowBlock; ++r) {
    const int8_t* w = w0 + static_cast<int64_t>(r) * depth;
    int32_t a = 0;
    for (int k = 0; k < d4; k += kGroup) {
      const uint32_t v = load_word(w + k);
      a = dsp::smlad(dsp::sxtb16(v), load_word(x + k), a);
      a = dsp::smlad(dsp::sxtb16_ror8(v), load_word(x + k + 2), a);
    }
    acc[r] = a;
  }
}
#endif

void gemv(const int16_t* x, int depth, const int8_t* weight, int o_begin, int o_end, int32_t* acc) {
  const int d4 = depth / kGroup * kGroup;
  int o = o_begin;
  for (; o + kRowBlock <= o_end; o += kRowBlock) {
    const int8_t* w0 = weight + static_cast<int64_t>(o) * depth;
    const int8_t* w1 = w0 + depth;
    const int8_t* w2 = w1 + depth;
    const int8_t* w3 = w2 + depth;
    int32_t a[kRowBlock];
    dot_4rows(x, w0, depth, a);
    acc[o - o_begin] = a[0] + dot_tail(w0, x, d4, depth);
    acc[o - o_begin + 1] = a[1] + dot_tail(w1, x, d4, depth);
    acc[o - o_begin + 2] = a[2] + dot_tail(w2, x, d4, depth);
    acc[o - o_begin + 3] = a[3] + dot_tail(w3, x, d4, depth);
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
