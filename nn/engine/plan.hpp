// Static activation-arena plans, computed at compile time from a preset. The towers run one
// after the other, so every tower-local tensor is reused by the second tower; only the
// (quantised) input lives across both. Two ping-pong slots hold a tower's activations:
// a layer reads one slot and writes the other, so a slot is sized by the largest tensor ever
// placed in it. Internal header of nn/engine (included by engine.hpp).
#pragma once

#include <cstddef>
#include <cstdint>

#include "nn/model/model.hpp"

namespace canopy::nn {

inline constexpr std::size_t kArenaAlignment = 64;  // every region starts on a cache line

constexpr std::size_t align_arena(std::size_t v) {
  return (v + kArenaAlignment - 1) / kArenaAlignment * kArenaAlignment;
}
constexpr std::size_t max_sz(std::size_t a, std::size_t b) { return a > b ? a : b; }

// One region: [offset, offset + bytes) of the arena.
struct Region {
  std::size_t offset;
  std::size_t bytes;
};

// Per-channel requantisation state the int8 engines precompute in prepare().
constexpr std::size_t tower_channels(const Preset& p, int tower) {
  std::size_t n = 0;
  for (int l = 0; l < kLayersPerTower; ++l)
    n += static_cast<std::size_t>(layer_spec(p, tower, l).out_channels);
  return n;
}
constexpr std::size_t total_channels(const Preset& p) {
  return tower_channels(p, 0) + tower_channels(p, 1);
}
// int32 multiplier + int32 shift per output channel; heads: float dequant scale instead.
inline constexpr std::size_t kQuantBytesPerChannel = 8;
inline constexpr std::size_t kInputLutBytes = 256;  // uint8 pixel -> int8 input, per model

struct ArenaPlan {
  Region input;     // float: H*W*3 floats; int8: H*W*3 int8 (lives across both towers)
  Region slot_a;    // ping-pong slot A (layers 0, 2, 4, ... write here; see engine sources)
  Region slot_b;    // ping-pong slot B
  Region scratch;   // optimised kernels: im2col row, conv row pair, widened dense input
  Region quant;     // int8: per-channel multipliers/shifts, head scales, input LUT
  std::size_t total;
};

// ---- Unfused plan (float reference and int8 reference) ----------------------------------
// Layer sequence per tower: conv1 (in->A), pool (A->B), conv2 (B->A), pool (A->B),
// conv3 (B->A), pool (A->B), fc1 (B->A), fc2 (A->B), fc3 (B->A), head (A->outputs).
constexpr ArenaPlan plan_unfused(const Preset& p, std::size_t elem_bytes, bool with_quant) {
  std::size_t a = 0;
  std::size_t b = 0;
  for (int l = 0; l < kConvCount; ++l) {
    const LayerSpec s = layer_spec(p, 0, l);  // conv shapes are the same in both towers
    a = max_sz(a, static_cast<std::size_t>(s.conv_out.count()));
    b = max_sz(b, static_cast<std::size_t>(s.out.count()));
  }
  for (int l = kConvCount; l < kLayersPerTower - 1; ++l) {
    const std::size_t n = static_cast<std::size_t>(layer_spec(p, 0, l).out.count());
    if ((l - kConvCount) % 2 == 0) a = max_sz(a, n); else b = max_sz(b, n);
  }
  ArenaPlan plan{};
  std::size_t at = 0;
  plan.input = {at, align_arena(static_cast<std::size_t>(input_shape(p).count()) * elem_bytes)};
  at += plan.input.bytes;
  plan.slot_a = {at, align_arena(a * elem_bytes)};
  at += plan.slot_a.bytes;
  plan.slot_b = {at, align_arena(b * elem_bytes)};
  at += plan.slot_b.bytes;
  plan.scratch = {at, 0};
  plan.quant = {at, with_quant ? align_arena(total_channels(p) * kQuantBytesPerChannel +
                                             kInputLutBytes)
                               : 0};
  at += plan.quant.bytes;
  plan.total = at;
  return plan;
}

// ---- Fused plan (optimised int8: conv + ReLU + pool in one pass, a pooled row at a time) --
// conv1 (in->A), conv2 (A->B), conv3 (B->A), fc1 (A->B), fc2 (B->A), fc3 (A->B), head (B).
// Scratch holds one conv layer's working set, the larger of the two kernel families' (one
// plan for every build, so a board's static arena is the size the host tools report):
// - row-wise (AVX2 / portable): im2col of one conv output row as int16 (x - zp), depth padded
//   to 16, plus two int8 conv output rows;
// - pool-window (Cortex-M4): im2col of one pooled row as 2x2 pool windows, int16 pairs
//   [window][k pair][4 pixels], plus one output-channel pair's widened weights [k pair][2];
// dense layers widen their input to int16 there.
inline constexpr int kDepthPad = 16;
constexpr int padded_depth(int depth) { return (depth + kDepthPad - 1) / kDepthPad * kDepthPad; }

// The AVX2 conv1 im2col reads up to 16 bytes from a 9-byte span and stores 16 int16 for it:
// slack after the im2col row and after the input region keeps both inside their regions.
inline constexpr std::size_t kIm2colSlackBytes = 32;

constexpr std::size_t conv_rowwise_col_bytes(const LayerSpec& s) {
  return align_arena(static_cast<std::size_t>(s.conv_out.w) *
                     static_cast<std::size_t>(padded_depth(s.depth)) * 2u + kIm2colSlackBytes);
}
constexpr std::size_t conv_rowwise_scratch_bytes(const LayerSpec& s) {
  const std::size_t rows = 2u * static_cast<std::size_t>(s.conv_out.w) *
                           static_cast<std::size_t>(s.out_channels);
  return conv_rowwise_col_bytes(s) + align_arena(rows);
}

// Pool-window layout: int16 pairs per pixel and kernel position, depth rounded up to a
// multiple of 4 (conv1: 27 -> 14 pairs), so the pair count is even.
inline constexpr int kPoolWindowPixels = kPoolSize * kPoolSize;
constexpr int pool_window_pairs(const LayerSpec& s) { return (s.depth + 3) / 4 * 2; }
constexpr std::size_t pool_window_col_bytes(const LayerSpec& s) {
  return align_arena(static_cast<std::size_t>(s.out.w) * kPoolWindowPixels *
                     static_cast<std::size_t>(pool_window_pairs(s)) * 4u);
}
constexpr std::size_t pool_window_scratch_bytes(const LayerSpec& s) {
  return pool_window_col_bytes(s) + align_arena(static_cast<std::size_t>(pool_window_pairs(s)) * 8u);
}

constexpr std::size_t conv_scratch_bytes(const LayerSpec& s) {
  return max_sz(conv_rowwise_scratch_bytes(s), pool_window_scratch_bytes(s));
}
constexpr std::size_t dense_scratch_bytes(const LayerSpec& s) {
  return align_arena(static_cast<std::size_t>(padded_depth(s.depth)) * 2u);
}

constexpr ArenaPlan plan_fused_int8(const Preset& p) {
  std::size_t a = 0;
  std::size_t b = 0;
  std::size_t scratch = 0;
  for (int l = 0; l < kLayersPerTower - 1; ++l) {
    const LayerSpec s = layer_spec(p, 0, l);
    const std::size_t n = static_cast<std::size_t>(s.out.count());
    if (l % 2 == 0) a = max_sz(a, n); else b = max_sz(b, n);
  }
  for (int t = 0; t < kTowerCount; ++t) {
    for (int l = 0; l < kLayersPerTower; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      scratch = max_sz(scratch, s.kind == LayerKind::conv_relu_pool ? conv_scratch_bytes(s)
                                                                     : dense_scratch_bytes(s));
    }
  }
  ArenaPlan plan{};
  std::size_t at = 0;
  plan.input = {at, align_arena(static_cast<std::size_t>(input_shape(p).count()) + kIm2colSlackBytes)};
  at += plan.input.bytes;
  plan.slot_a = {at, align_arena(a)};
  at += plan.slot_a.bytes;
  plan.slot_b = {at, align_arena(b)};
  at += plan.slot_b.bytes;
  plan.scratch = {at, scratch};
  at += plan.scratch.bytes;
  plan.quant = {at, align_arena(total_channels(p) * kQuantBytesPerChannel + kInputLutBytes)};
  at += plan.quant.bytes;
  plan.total = at;
  return plan;
}

constexpr std::size_t float_arena_bytes(const Preset& p) { return plan_unfused(p, 4, false).total; }
constexpr std::size_t int8_reference_arena_bytes(const Preset& p) {
  return plan_unfused(p, 1, true).total;
}
constexpr std::size_t int8_arena_bytes(const Preset& p) { return plan_fused_int8(p).total; }

inline constexpr std::size_t kF405ArenaLimitBytes = 64 * 1024;
static_assert(int8_arena_bytes(kPresetF405) <= kF405ArenaLimitBytes,
              "f405 int8 arena must fit the 64 KB static arena");

}  // namespace canopy::nn
