// nn/model: the MTRL topology, described once. Every engine, the model file loader, the
// describe tool (and through its JSON, the Python trainer) derive shapes, parameter counts and
// MACs from the presets here. Pure constexpr data and arithmetic: never allocates, no I/O.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string_view>

namespace canopy::nn {

// ---- Fixed topology (DESIGN §6) ----------------------------------------------------------
inline constexpr int kTowerCount = 2;        // position tower, rotation tower
inline constexpr int kConvCount = 3;         // conv3x3 -> ReLU -> maxpool2 (x3)
inline constexpr int kDenseCount = 3;        // dense -> ReLU (x3)
inline constexpr int kLayersPerTower = kConvCount + kDenseCount + 1;  // + one stacked head
inline constexpr int kKernelSize = 3;        // conv3x3, valid, stride 1
inline constexpr int kPoolSize = 2;          // maxpool 2x2, stride 2, floor
inline constexpr int kInputChannels = 3;     // BGR
inline constexpr int kOutputCount = 7;       // x, y, z, qw, qx, qy, qz
inline constexpr float kInputMean = 27.824116f;  // subtracted from BGR 0..255 (one scalar)

enum class TowerId : uint8_t { position = 0, rotation = 1 };

// Heads per tower, in output order: position -> x, y, z; rotation -> qw, qx, qy, qz.
inline constexpr std::array<int, kTowerCount> kTowerHeads = {3, 4};
inline constexpr std::array<int, kTowerCount> kTowerFirstOutput = {0, 3};
inline constexpr std::array<std::string_view, kOutputCount> kOutputNames = {
    "x", "y", "z", "qw", "qx", "qy", "qz"};
inline constexpr std::array<std::string_view, kTowerCount> kTowerPrefix = {"pos", "rot"};
inline constexpr std::array<std::string_view, kLayersPerTower> kLayerNames = {
    "conv1", "conv2", "conv3", "fc1", "fc2", "fc3", "head"};

// A preset scales the input size and dense widths; the topology stays the same.
struct Preset {
  std::string_view name;
  uint8_t id;                               // stored in model files (1 paper, 2 f405)
  int input_h;
  int input_w;
  std::array<int, kConvCount> conv_channels;
  std::array<int, kDenseCount> dense_widths;
};

inline constexpr Preset kPresetPaper{"paper", 1, 224, 224, {16, 32, 64}, {500, 100, 20}};
// Sized for an STM32F405 (1 MB flash, 192 KB RAM): int8 weights ~0.5 MB, int8 arena <= 64 KB.
inline constexpr Preset kPresetF405{"f405", 2, 64, 64, {16, 32, 64}, {96, 32, 16}};
inline constexpr std::array<const Preset*, 2> kPresets = {&kPresetPaper, &kPresetF405};

// Returns nullptr when no preset has that name / id.
constexpr const Preset* find_preset(std::string_view name) {
  for (const Preset* p : kPresets) {
    if (p->name == name) return p;
  }
  return nullptr;
}
constexpr const Preset* find_preset(uint8_t id) {
  for (const Preset* p : kPresets) {
    if (p->id == id) return p;
  }
  return nullptr;
}

// ---- Derived layer table -----------------------------------------------------------------
struct Shape3 {
  int h;
  int w;
  int c;
  constexpr int64_t count() const { return int64_t{h} * w * c; }
  constexpr bool operator==(const Shape3&) const = default;
};

enum class LayerKind : uint8_t {
  conv_relu_pool,  // conv3x3 valid + bias -> ReLU -> maxpool 2x2
  dense_relu,      // dense + bias -> ReLU
  head,            // dense + bias, linear, one row per output of the tower (float outputs)
};

struct LayerSpec {
  LayerKind kind;
  Shape3 in;            // dense layers: {1, 1, features}; conv input is HWC
  Shape3 conv_out;      // conv output before pooling; dense: {1, 1, out_features}
  Shape3 out;           // after pooling (== conv_out for dense)
  int out_channels;     // conv output channels / dense output features
  int depth;            // weights per output channel: 9*Cin for conv, in features for dense
  // Weight tensor shape: conv OHWI {Cout, 3, 3, Cin}; dense/head {out, in}.
  std::array<int, 4> weight_shape;
  int weight_rank;
  constexpr int64_t weight_count() const { return int64_t{out_channels} * depth; }
  constexpr int64_t bias_count() const { return out_channels; }
  constexpr int64_t parameters() const { return weight_count() + bias_count(); }
  constexpr int64_t macs() const { return conv_out.count() * depth; }
};

constexpr Shape3 input_shape(const Preset& p) { return {p.input_h, p.input_w, kInputChannels}; }

// Layer `index` (0..kLayersPerTower-1) of tower `tower` (0 position, 1 rotation).
constexpr LayerSpec layer_spec(const Preset& p, int tower, int index) {
  LayerSpec s{};
  Shape3 cur = input_shape(p);
  for (int i = 0; i <= index; ++i) {
    if (i < kConvCount) {
      const int cout = p.conv_channels[static_cast<std::size_t>(i)];
      const Shape3 conv{cur.h - (kKernelSize - 1), cur.w - (kKernelSize - 1), cout};
      const Shape3 pooled{conv.h / kPoolSize, conv.w / kPoolSize, cout};
      s = LayerSpec{LayerKind::conv_relu_pool, cur, conv, pooled, cout,
                    kKernelSize * kKernelSize * cur.c,
                    {cout, kKernelSize, kKernelSize, cur.c}, 4};
      cur = pooled;
    } else {
      const int in = static_cast<int>(cur.count());
      const bool is_head = (i == kLayersPerTower - 1);
      const int out = is_head ? kTowerHeads[static_cast<std::size_t>(tower)]
                              : p.dense_widths[static_cast<std::size_t>(i - kConvCount)];
      const Shape3 o{1, 1, out};
      s = LayerSpec{is_head ? LayerKind::head : LayerKind::dense_relu, Shape3{1, 1, in}, o, o,
                    out, in, {out, in, 0, 0}, 2};
      cur = o;
    }
  }
  return s;
}

constexpr int64_t preset_parameters(const Preset& p) {
  int64_t n = 0;
  for (int t = 0; t < kTowerCount; ++t)
    for (int l = 0; l < kLayersPerTower; ++l) n += layer_spec(p, t, l).parameters();
  return n;
}
constexpr int64_t preset_weight_count(const Preset& p) {
  int64_t n = 0;
  for (int t = 0; t < kTowerCount; ++t)
    for (int l = 0; l < kLayersPerTower; ++l) n += layer_spec(p, t, l).weight_count();
  return n;
}
constexpr int64_t preset_macs(const Preset& p) {
  int64_t n = 0;
  for (int t = 0; t < kTowerCount; ++t)
    for (int l = 0; l < kLayersPerTower; ++l) n += layer_spec(p, t, l).macs();
  return n;
}
// Bytes of weight data alone (no file headers): float32 everything, or int8 weights + int32
// biases.
constexpr int64_t preset_float_weight_bytes(const Preset& p) { return preset_parameters(p) * 4; }
constexpr int64_t preset_int8_weight_bytes(const Preset& p) {
  const int64_t w = preset_weight_count(p);
  return w + (preset_parameters(p) - w) * 4;
}

// Largest activation tensor (elements) anywhere in a tower: used by arena planners.
constexpr int64_t preset_flatten_features(const Preset& p) {
  return layer_spec(p, 0, kConvCount).in.c;
}

static_assert(preset_parameters(kPresetPaper) == 43'416'555, "paper preset: DESIGN §6 count");
static_assert(preset_flatten_features(kPresetPaper) == 26 * 26 * 64, "HWC flatten 43264");

}  // namespace canopy::nn
