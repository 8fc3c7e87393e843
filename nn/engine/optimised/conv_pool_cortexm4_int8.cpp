// Fused conv3x3 (valid, stride 1) + bias + ReLU (clamp) + maxpool 2x2 for one pooled row, for
// the Armv7E-M DSP extension (Cortex-M4). The register block is one 2x2 pool window x two
// output channels: eight int32 accumulators, so the pool is a max over a channel's four
// accumulators and each pooled output is requantised once (exact: requantisation is
// monotonic, see pair_max_then_requant()). Per pooled row:
//   1. im2col of every pool window into int16 pairs (x - zp), laid out [window][k pair][pixel],
//      widened with SXTB16, which takes bytes (0, 2) and, rotated, (1, 3) of a word: each group
//      of 4 activations becomes the pairs (k, k+2), (k+1, k+3);
//   2. per output-channel pair, its weights widened the same way into [k pair][channel] (the
//      pairing matches, so SMLAD sums the right products with no re-shuffle of activations);
//   3. per window: the dot kernel, 11 instructions per 16 MACs on the DSP path (LDRD weight
//      pair, 2 LDRD activation pairs, 8 SMLAD) and the max in registers, then requantise
//      with the channel pair's values loaded once, store.
// A row is split into parts for sliced jobs (row_parts()): step 1 in blocks of windows, then
// steps 2-3 per channel pair. Where the DSP extension is absent (host tests) the same steps
// run on dsp.hpp's C versions.
#include <cstring>

#include "firmware/base/base.hpp"
#include "nn/engine/fixed_point.hpp"
#include "nn/engine/optimised/dsp.hpp"
#include "nn/engine/optimised/optimised_ops.hpp"
#include "nn/engine/optimised/requant_cortexm4.hpp"
#include "nn/engine/plan.hpp"

namespace canopy::nn::opt {
namespace {

constexpr int kAccs = kPoolWindowPixels * 2;  // 4 pixels x 2 output channels
constexpr int kGroup = 4;                     // int8 values per word
// conv1 (Cin = 3): a kernel row is 9 bytes; its first 8 are two words, the ninth of each of
// the three rows is paired separately (pairs 12 and 13, the last padded with 0).
constexpr int kRgbSpan = kKernelSize * kInputChannels;
constexpr int kRgbPairs = 14;

inline uint32_t load_word(const int8_t* p) {
  uint32_t v;
  std::memcpy(&v, p, sizeof v);  // LDR: Cortex-M4 reads unaligned words in hardware
  return v;
}

// Pixel i of the window at conv column x0, conv row y0: (y0 + i / 2, x0 + i % 2).
inline const int8_t* pixel_src(Shape3 in_shape, const int8_t* in, int y0, int x0, int i) {
  const int y = y0 + i / kPoolSize;
  const int x = x0 + i % kPoolSize;
  return in + (static_cast<int64_t>(y) * in_shape.w + x) * in_shape.c;
}

// One window's im2col, Cin a multiple of 4: col[k pair][pixel].
void im2col_window(Shape3 in_shape, const int8_t* in, int y0, int x0, uint32_t zz, uint32_t* col) {
  const int span = kKernelSize * in_shape.c;  // bytes of one kernel row, contiguous
  const int64_t row_stride = static_cast<int64_t>(in_shape.w) * in_shape.c;
  for (int i = 0; i < kPoolWindowPixels; ++i) {
    const int8_t* src = pixel_src(in_shape, in, y0, x0, i);
    uint32_t* dst = col + i;
    for (int ky = 0; ky < kKernelSize; ++ky, src += row_stride) {
      for (int k = 0; k < span; k += kGroup) {
        const uint32_t v = load_word(src + k);
        dst[0] = dsp::ssub16(dsp::sxtb16(v), zz);
        dst[kPoolWindowPixels] = dsp::ssub16(dsp::sxtb16_ror8(v), zz);
        dst += 2 * kPoolWindowPixels;
      }
    }
  }
}

// conv1's im2col (Cin = 3): pairs 0-11 from the first 8 bytes of each kernel row, then
// (row0[8], row1[8]) and (row2[8], 0). widen_weights_rgb() uses the same order.
void im2col_window_rgb(Shape3 in_shape, const int8_t* in, int y0, int x0, int32_t zp, uint32_t zz,
                       uint32_t* col) {
  const int64_t row_stride = static_cast<int64_t>(in_shape.w) * in_shape.c;
  // Pairs 4 * ky .. 4 * ky + 3 of one pixel from kernel row ky (stride: one pixel's word).
  const auto row = [zz](const int8_t* src, uint32_t* dst) {
    const uint32_t a = load_word(src);
    const uint32_t b = load_word(src + kGroup);
    dst[0 * kPoolWindowPixels] = dsp::ssub16(dsp::sxtb16(a), zz);
    dst[1 * kPoolWindowPixels] = dsp::ssub16(dsp::sxtb16_ror8(a), zz);
    dst[2 * kPoolWindowPixels] = dsp::ssub16(dsp::sxtb16(b), zz);
    dst[3 * kPoolWindowPixels] = dsp::ssub16(dsp::sxtb16_ror8(b), zz);
  };
  for (int i = 0; i < kPoolWindowPixels; ++i) {
    const int8_t* r0 = pixel_src(in_shape, in, y0, x0, i);
    const int8_t* r1 = r0 + row_stride;
    const int8_t* r2 = r1 + row_stride;
    uint32_t* dst = col + i;
    row(r0, dst);
    row(r1, dst + 4 * kPoolWindowPixels);
    row(r2, dst + 8 * kPoolWindowPixels);
    dst[12 * kPoolWindowPixels] = dsp::pack16(int32_t{r0[kRgbSpan - 1]} - zp, int32_t{r1[kRgbSpan - 1]} - zp);
    dst[13 * kPoolWindowPixels] = dsp::pack16(int32_t{r2[kRgbSpan - 1]} - zp, 0);
  }
}

// Weights of output channels c, c + 1 as [k pair][channel], Cin a multiple of 4.
void widen_weights(const int8_t* w0, const int8_t* w1, int depth, uint32_t* dst) {
  for (int k = 0; k < depth; k += kGroup, dst += 4) {
    const uint32_t a = load_word(w0 + k);
    const uint32_t b = load_word(w1 + k);
    dst[0] = dsp::sxtb16(a);
    dst[1] = dsp::sxtb16(b);
    dst[2] = dsp::sxtb16_ror8(a);
    dst[3] = dsp::sxtb16_ror8(b);
  }
}

// conv1's weights in im2col_window_rgb()'s pair order (OHWI: k = ky * 9 + kx * 3 + c).
void widen_weights_rgb(const int8_t* w0, const int8_t* w1, uint32_t* dst) {
  const int8_t* w[2] = {w0, w1};
  for (int ch = 0; ch < 2; ++ch) {
    uint32_t* d = dst + ch;
    for (int ky = 0; ky < kKernelSize; ++ky) {
      const int8_t* r = w[ch] + ky * kRgbSpan;
      d[0] = dsp::pack16(r[0], r[2]);
      d[2] = dsp::pack16(r[1], r[3]);
      d[4] = dsp::pack16(r[4], r[6]);
      d[6] = dsp::pack16(r[5], r[7]);
      d += 8;
    }
    d[0] = dsp::pack16(w[ch][kRgbSpan - 1], w[ch][2 * kRgbSpan - 1]);
    d[2] = dsp::pack16(w[ch][3 * kRgbSpan - 1], 0);
  }
}

// acc[p * 2 + c] = sum over k pairs of w[kp][c] . x[kp][p] (two products per SMLAD): the
// plain version, for targets without the DSP extension and for layers with left shifts.
void dot_window_pair(const uint32_t* w, const uint32_t* x, int pairs, int32_t* acc) {
  int32_t a[kAccs] = {};
  for (int kp = 0; kp < pairs; ++kp, w += 2, x += kPoolWindowPixels) {
    for (int p = 0; p < kPoolWindowPixels; ++p) {
      a[p * 2] = dsp::smlad(w[0], x[p], a[p * 2]);
      a[p * 2 + 1] = dsp::smlad(w[1], x[p], a[p * 2 + 1]);
    }
  }
  for (int i = 0; i < kAccs; ++i) acc[i] = a[i];
}

inline int32_t max2(int32_t a, int32_t b) { return a > b ? a : b; }

// top[0], top[1] = each channel's largest accumulator over the window. `pairs` is even and
// >= 2; w and x are 8-byte aligned.
#if defined(__ARM_FEATURE_DSP) && defined(__thumb2__)
// One k pair: weights of both channels (r2, r3), pixels 0-1 then 2-3 (r12, lr), r4-r11 the
// accumulators in dot_window_pair()'s order.
#define CANOPY_M4_PAIR                  \
  "ldrd r2, r3, [r0], #8\n\t"           \
  "ldrd r12, lr, [r1], #8\n\t"          \
  "smlad r4, r2, r12, r4\n\t"           \
  "smlad r5, r3, r12, r5\n\t"           \
  "smlad r6, r2, lr, r6\n\t"            \
  "smlad r7, r3, lr, r7\n\t"            \
  "ldrd r12, lr, [r1], #8\n\t"          \
  "smlad r8, r2, r12, r8\n\t"           \
  "smlad r9, r3, r12, r9\n\t"           \
  "smlad r10, r2, lr, r10\n\t"          \
  "smlad r11, r3, lr, r11\n\t"
// The first k pair of a window: SMUAD (no accumulate) in place of zeroing the accumulators.
#define CANOPY_M4_FIRST_PAIR            \
  "ldrd r2, r3, [r0], #8\n\t"           \
  "ldrd r12, lr, [r1], #8\n\t"          \
  "smuad r4, r2, r12\n\t"               \
  "smuad r5, r3, r12\n\t"               \
  "smuad r6, r2, lr\n\t"                \
  "smuad r7, r3, lr\n\t"                \
  "ldrd r12, lr, [r1], #8\n\t"          \
  "smuad r8, r2, r12\n\t"               \
  "smuad r9, r3, r12\n\t"               \
  "smuad r10, r2, lr\n\t"               \
  "smuad r11, r3, lr\n\t"
#define CANOPY_M4_4_PAIRS CANOPY_M4_PAIR CANOPY_M4_PAIR CANOPY_M4_PAIR CANOPY_M4_PAIR
// dst = max(dst, src), signed.
#define CANOPY_M4_MAX(dst, src) "cmp " dst ", " src "\n\tit lt\n\tmovlt " dst ", " src "\n\t"
// r4 = max(r4, r6, r8, r10) (channel 0), r5 = max(r5, r7, r9, r11) (channel 1).
#define CANOPY_M4_WINDOW_MAX                                                          \
  CANOPY_M4_MAX("r4", "r6") CANOPY_M4_MAX("r8", "r10") CANOPY_M4_MAX("r4", "r8")      \
  CANOPY_M4_MAX("r5", "r7") CANOPY_M4_MAX("r9", "r11") CANOPY_M4_MAX("r5", "r9")

// AAPCS: r0 = w, r1 = x, r2 = pairs, r3 = top. Every register is in use inside the loop, so
// the loop ends and top live on the stack ([sp] end of x, [sp, #4] top, [sp, #8] end of the
// leading pairs). pairs % 8 == 0: the first eight start with SMUAD (no zeroing); otherwise
// the pairs % 8 leading ones two per iteration. Then eight per iteration (88 MAC instructions
// + 3 of loop control); the max over the window's pixels in registers.
[[gnu::naked, gnu::noinline]] void max_window_pair(const uint32_t* /*w*/, const uint32_t* /*x*/,
                                                  int /*pairs*/, int32_t* /*top*/) {
  __asm__ volatile(
      "push {r4-r11, lr}\n\t"
      "sub sp, sp, #16\n\t"
      "str r3, [sp, #4]\n\t"
      "add r3, r1, r2, lsl #4\n\t"  // end of x: 16 bytes per pair
      "str r3, [sp]\n\t"
      "tst r2, #7\n\t"
      "bne 4f\n\t"
      CANOPY_M4_FIRST_PAIR CANOPY_M4_PAIR CANOPY_M4_PAIR CANOPY_M4_PAIR CANOPY_M4_4_PAIRS
      "b 1f\n\t"
      "4:\n\t"
      "movs r4, #0\n\t"
      "movs r5, #0\n\t"
      "movs r6, #0\n\t"
      "movs r7, #0\n\t"
      "mov r8, #0\n\t"
      "mov r9, #0\n\t"
      "mov r10, #0\n\t"
      "mov r11, #0\n\t"
      "and r3, r2, #6\n\t"
      "cbz r3, 1f\n\t"
      "add r3, r1, r3, lsl #4\n\t"
      "str r3, [sp, #8]\n\t"
      "0:\n\t"
      CANOPY_M4_PAIR CANOPY_M4_PAIR
      "ldr r2, [sp, #8]\n\t"
      "cmp r1, r2\n\t"
      "bne 0b\n\t"
      "1:\n\t"
      "ldr r2, [sp]\n\t"
      "cmp r1, r2\n\t"
      "beq 3f\n\t"
      "2:\n\t"
      CANOPY_M4_4_PAIRS CANOPY_M4_4_PAIRS
      "ldr r2, [sp]\n\t"
      "cmp r1, r2\n\t"
      "bne 2b\n\t"
      "3:\n\t"
      CANOPY_M4_WINDOW_MAX
      "ldr r3, [sp, #4]\n\t"
      "strd r4, r5, [r3]\n\t"
      "add sp, sp, #16\n\t"
      "pop {r4-r11, pc}\n\t");
}

// conv1 (kRgbPairs = 14 pairs): unrolled, no loop control; r2 (top) saved at [sp].
[[gnu::naked, gnu::noinline]] void max_window_pair_rgb(const uint32_t* /*w*/, const uint32_t* /*x*/,
                                                      int32_t* /*top*/) {
  __asm__ volatile(
      "push {r2-r11, lr}\n\t"
      CANOPY_M4_FIRST_PAIR CANOPY_M4_PAIR
      CANOPY_M4_4_PAIRS CANOPY_M4_4_PAIRS CANOPY_M4_4_PAIRS
      CANOPY_M4_WINDOW_MAX
      "ldr r3, [sp]\n\t"
      "strd r4, r5, [r3]\n\t"
      "pop {r2-r11, pc}\n\t");
}
#undef CANOPY_M4_WINDOW_MAX
#undef CANOPY_M4_4_PAIRS
#undef CANOPY_M4_FIRST_PAIR
#undef CANOPY_M4_MAX
#undef CANOPY_M4_PAIR
#else
void max_window_pair(const uint32_t* w, const uint32_t* x, int pairs, int32_t* top) {
  int32_t a[kAccs];
  dot_window_pair(w, x, pairs, a);
  top[0] = max2(max2(a[0], a[2]), max2(a[4], a[6]));
  top[1] = max2(max2(a[1], a[3]), max2(a[5], a[7]));
}
void max_window_pair_rgb(const uint32_t* w, const uint32_t* x, int32_t* top) {
  max_window_pair(w, x, kRgbPairs, top);
}
#endif

// One output channel's requantisation with no left shift (shift <= 0), its per-channel
// values loaded once per call: requant_m4(acc + bias) bit for bit.
struct ChannelRequant {
  int32_t bias;
  int32_t multiplier;
  int32_t right;
  uint32_t mask;  // 2^right - 1
};
inline ChannelRequant channel_requant(const Requant& q, int c) {
  const int32_t right = -q.shift[c];
  return {q.bias[c], q.multiplier[c], right, (1u << right) - 1u};
}
inline int8_t requant_right(int32_t acc, const ChannelRequant& r, int32_t zp, int32_t lo, int32_t hi) {
  const int64_t ab = int64_t{acc + r.bias} * int64_t{r.multiplier};
  const auto h = static_cast<int32_t>((ab + (int64_t{1} << 30)) >> 31);
  const auto remainder = static_cast<int32_t>(static_cast<uint32_t>(h) & r.mask);
  const auto threshold = static_cast<int32_t>((r.mask >> 1) + (static_cast<uint32_t>(h) >> 31));
  int32_t v = (h >> r.right) + (remainder > threshold ? 1 : 0) + zp;
  v = v < lo ? lo : v;
  v = v > hi ? hi : v;
  return static_cast<int8_t>(v);
}

// The row's outputs of channels c, c + 1 when neither shifts left. The max
// over the window of requant(acc + bias) is requant(max acc + bias): with no left shift,
// requantisation is monotonic non-decreasing in acc (SRDHM with a multiplier >= 0, RDPOT,
// +zp and the clamp all are).
void pair_max_then_requant(const uint32_t* wpair, const uint32_t* col, int pairs, int windows,
                           const Requant& q, int c, int cout, int8_t* o) {
  const ChannelRequant r0 = channel_requant(q, c);
  const ChannelRequant r1 = channel_requant(q, c + 1);
  const int window_words = kPoolWindowPixels * pairs;
  for (int b = 0; b < windows; ++b, col += window_words, o += cout) {
    int32_t top[2];
    if (pairs == kRgbPairs) {
      max_window_pair_rgb(wpair, col, top);
    } else {
      max_window_pair(wpair, col, pairs, top);
    }
    o[0] = requant_right(top[0], r0, q.output_zp, q.act_min, q.act_max);
    o[1] = requant_right(top[1], r1, q.output_zp, q.act_min, q.act_max);
  }
}

// The same with left shifts, whose wrap the reference reproduces: requantise each of the
// window's four pixels, then take the max.
void pair_requant_then_max(const uint32_t* wpair, const uint32_t* col, int pairs, int windows,
                           const Requant& q, int c, int cout, int8_t* o) {
  const int window_words = kPoolWindowPixels * pairs;
  for (int b = 0; b < windows; ++b, col += window_words, o += cout) {
    int32_t acc[kAccs];
    dot_window_pair(wpair, col, pairs, acc);
    for (int ch = 0; ch < 2; ++ch) {
      int8_t best = fx::kInt8Min;
      for (int p = 0; p < kPoolWindowPixels; ++p) {
        const int8_t v = requant_m4(acc[p * 2 + ch] + q.bias[c + ch], q.multiplier[c + ch],
                                    q.shift[c + ch], q);
        best = v > best ? v : best;
      }
      o[ch] = best;
    }
  }
}


// A row runs in parts of at most about 8,000 instructions, so a sliced job can stop often:
// first the im2col of the row's windows in blocks of at most kIm2colValues values, then per
// output-channel pair its windows in blocks of at most kPartMacs MACs (the pair's first block
// widens its weights into scratch, where its later blocks find them).
constexpr int kIm2colValues = 2048;
constexpr int kPartMacs = 8192;

struct Blocks {
  int per_block;  // windows
  int count;
};
Blocks window_blocks(int windows, int per_window, int limit) {
  const int most = per_window < limit ? limit / per_window : 1;
  const int count = (windows + most - 1) / most;
  return {(windows + count - 1) / count, count};  // evened out
}
struct RowParts {
  Blocks im2col;
  Blocks compute;
  int parts;  // im2col.count + channel pairs * compute.count
};
RowParts row_parts(const LayerSpec& s) {
  const Blocks im2col = window_blocks(s.out.w, kPoolWindowPixels * s.depth, kIm2colValues);
  const Blocks compute = window_blocks(s.out.w, kPoolWindowPixels * 2 * s.depth, kPartMacs);
  return {im2col, compute, im2col.count + s.out_channels / 2 * compute.count};
}
}  // namespace

int conv_row_parts(const LayerSpec& s) { return row_parts(s).parts; }
int64_t conv_part_macs(const LayerSpec& s) {
  return int64_t{kPoolWindowPixels} * row_parts(s).compute.per_block * 2 * s.depth;
}

int64_t conv_pool_row_optimised_int8(const LayerSpec& s, const int8_t* in, int32_t input_zp,
                                     const int8_t* weight, const Requant& q, int r, int part,
                                     int count, std::byte* scratch, int8_t* out) {
  const Shape3 in_shape = s.in;
  const int cout = s.out_channels;
  const int windows = s.out.w;
  const int depth = s.depth;
  const int pairs = pool_window_pairs(s);
  const bool rgb = in_shape.c == kInputChannels;
  const RowParts rp = row_parts(s);
  CANOPY_ASSERT(rgb ? pairs == kRgbPairs : in_shape.c % kGroup == 0);
  CANOPY_ASSERT(cout % 2 == 0 && part >= 0 && count >= 1 && part + count <= rp.parts);
  auto* col = reinterpret_cast<uint32_t*>(scratch);
  auto* wpair = reinterpret_cast<uint32_t*>(scratch + pool_window_col_bytes(s));
  const int window_words = kPoolWindowPixels * pairs;
  const uint32_t zz = dsp::pack16(input_zp, input_zp);
  int8_t* o_row = out + static_cast<int64_t>(r) * windows * cout;
  int64_t macs = 0;
  for (const int end = part + count; part < end; ++part) {
    if (part < rp.im2col.count) {
      const int b_begin = part * rp.im2col.per_block;
      const int b_end = b_begin + rp.im2col.per_block < windows ? b_begin + rp.im2col.per_block : windows;
      uint32_t* c = col + static_cast<int64_t>(b_begin) * window_words;
      for (int b = b_begin; b < b_end; ++b, c += window_words) {
        if (rgb) {
          im2col_window_rgb(in_shape, in, kPoolSize * r, kPoolSize * b, input_zp, zz, c);
        } else {
          im2col_window(in_shape, in, kPoolSize * r, kPoolSize * b, zz, c);
        }
      }
      continue;
    }
    const int k = part - rp.im2col.count;
    const int c = k / rp.compute.count * 2;
    const int block = k % rp.compute.count;
    if (block == 0) {
      const int8_t* w0 = weight + static_cast<int64_t>(c) * depth;
      if (rgb) {
        widen_weights_rgb(w0, w0 + depth, wpair);
      } else {
        widen_weights(w0, w0 + depth, depth, wpair);
      }
    }
    const int b_begin = block * rp.compute.per_block;
    const int b_end = b_begin + rp.compute.per_block < windows ? b_begin + rp.compute.per_block : windows;
    const uint32_t* c0 = col + static_cast<int64_t>(b_begin) * window_words;
    int8_t* o = o_row + static_cast<int64_t>(b_begin) * cout + c;
    if (q.shift[c] > 0 || q.shift[c + 1] > 0) {
      pair_requant_then_max(wpair, c0, pairs, b_end - b_begin, q, c, cout, o);
    } else {
      pair_max_then_requant(wpair, c0, pairs, b_end - b_begin, q, c, cout, o);
    }
    macs += int64_t{kPoolWindowPixels} * (b_end - b_begin) * 2 * depth;
  }
  return macs;
}

}  // namespace canopy::nn::opt
