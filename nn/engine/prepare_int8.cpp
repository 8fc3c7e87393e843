// prepare_int8: validates an int8 model for the TFLite arithmetic and precomputes per-channel
// multipliers, shifts, head scales and the input lookup table. Shared by both int8 engines.
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "nn/engine/engine.hpp"
#include "nn/engine/fixed_point.hpp"
#include "nn/engine/engine_internal.hpp"

namespace canopy::nn {

Unexpected<EngineError> engine_fail(EngineErrorCode code, const char* fmt, ...) {
  EngineError e{code, {}};
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(e.message.data(), e.message.size(), fmt, args);
  va_end(args);
  return unexpected(e);
}

Status<EngineError> check_arena(std::span<std::byte> arena, std::size_t need) {
  if (reinterpret_cast<uintptr_t>(arena.data()) % kArenaAlignment != 0) {
    return engine_fail(EngineErrorCode::arena_misaligned, "arena is not %zu-byte aligned",
                       kArenaAlignment);
  }
  if (arena.size() < need) {
    return engine_fail(EngineErrorCode::arena_too_small, "arena has %zu bytes, plan needs %zu",
                       arena.size(), need);
  }
  return {};
}

Status<EngineError> check_image(const Preset& p, const ImageView& image) {
  if (image.bgr == nullptr || image.h != p.input_h || image.w != p.input_w) {
    return engine_fail(EngineErrorCode::bad_image, "image is %dx%d, preset '%.*s' needs %dx%d",
                       image.w, image.h, static_cast<int>(p.name.size()), p.name.data(),
                       p.input_w, p.input_h);
  }
  return {};
}

namespace {
// Largest left shift the requantiser accepts (x * 2^shift must stay meaningful).
constexpr int32_t kMaxLeftShift = 30;
constexpr int64_t kMaxAbsInputOffset = 255;  // |x - zp| for int8 x and zp
}  // namespace

Status<EngineError> prepare_int8(const format::ModelView& model, std::span<std::byte> quant,
                                 Int8Prepared& prep) {
  if (model.kind != format::ModelKind::int8 || model.preset == nullptr) {
    return engine_fail(EngineErrorCode::wrong_kind, "int8 engine needs an int8 model");
  }
  const Preset& p = *model.preset;
  const std::size_t need = total_channels(p) * kQuantBytesPerChannel + kInputLutBytes;
  if (quant.size() < need) {
    return engine_fail(EngineErrorCode::arena_too_small, "quant region has %zu bytes, needs %zu",
                       quant.size(), need);
  }
  auto* words = reinterpret_cast<int32_t*>(quant.data());
  std::size_t at = 0;
  prep.input_scale = model.input.scales[0];
  prep.input_zp = model.input.zero_points[0];
  for (int t = 0; t < kTowerCount; ++t) {
    float s_in = prep.input_scale;
    int32_t zp_in = prep.input_zp;
    for (int l = 0; l < kLayersPerTower; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      const format::LayerTensors& lt = model.layers[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)];
      Int8Layer& L = prep.layers[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)];
      const auto c = static_cast<std::size_t>(s.out_channels);
      L.weight = lt.weight.i8();
      L.bias = lt.bias.i32();
      L.input_zp = zp_in;
      L.input_scale = s_in;
      int32_t* mult = words + at;
      int32_t* shift = words + at + c;
      at += 2 * c;
      const bool head = s.kind == LayerKind::head;
      // Accumulator bound: sum |w| * 255 + |bias| must fit int32 (no wrap in any kernel).
      for (std::size_t o = 0; o < c; ++o) {
        int64_t bound = std::llabs(static_cast<long long>(L.bias[o]));
        const int8_t* w = L.weight + static_cast<int64_t>(o) * s.depth;
        for (int k = 0; k < s.depth; ++k) bound += std::abs(int32_t{w[k]}) * kMaxAbsInputOffset;
        if (bound > INT32_MAX) {
          return engine_fail(EngineErrorCode::accumulator_overflow,
                             "%.*s.%.*s channel %zu: |acc| may reach %lld > INT32_MAX",
                             static_cast<int>(kTowerPrefix[static_cast<std::size_t>(t)].size()),
                             kTowerPrefix[static_cast<std::size_t>(t)].data(),
                             static_cast<int>(kLayerNames[static_cast<std::size_t>(l)].size()),
                             kLayerNames[static_cast<std::size_t>(l)].data(), o,
                             static_cast<long long>(bound));
        }
      }
      if (head) {
        auto* scale = reinterpret_cast<float*>(mult);
        for (std::size_t o = 0; o < c; ++o) {
          scale[o] = static_cast<float>(static_cast<double>(s_in) *
                                        static_cast<double>(lt.weight.scales[o]));
          shift[o] = 0;
        }
        L.head_scale = scale;
        continue;
      }
      const float s_out = lt.output.scales[0];
      const int32_t zp_out = lt.output.zero_points[0];
      for (std::size_t o = 0; o < c; ++o) {
        const double eff = static_cast<double>(s_in) * static_cast<double>(lt.weight.scales[o]) /
                           static_cast<double>(s_out);
        const QuantizedMultiplier qm = quantize_multiplier(eff);
        if (!std::isfinite(eff) || qm.shift > kMaxLeftShift) {
          return engine_fail(EngineErrorCode::bad_multiplier,
                             "%.*s.%.*s channel %zu: effective scale %g out of range",
                             static_cast<int>(kTowerPrefix[static_cast<std::size_t>(t)].size()),
                             kTowerPrefix[static_cast<std::size_t>(t)].data(),
                             static_cast<int>(kLayerNames[static_cast<std::size_t>(l)].size()),
                             kLayerNames[static_cast<std::size_t>(l)].data(), o, eff);
        }
        mult[o] = qm.multiplier;
        shift[o] = qm.shift;
      }
      L.multiplier = mult;
      L.shift = shift;
      L.output_zp = zp_out;
      L.output_scale = s_out;
      L.act_min = zp_out > fx::kInt8Min ? zp_out : fx::kInt8Min;  // fused ReLU
      L.act_max = fx::kInt8Max;
      s_in = s_out;
      zp_in = zp_out;
    }
  }
  auto* lut = reinterpret_cast<int8_t*>(words + at);
  for (int v = 0; v < 256; ++v) {
    lut[v] = quantize_value(static_cast<float>(v) - model.input_mean, prep.input_scale,
                            prep.input_zp);
  }
  prep.input_lut = lut;
  return {};
}

void dequantize_heads(const Int8Layer& L, int n, const int32_t* acc, float* out) {
  for (int o = 0; o < n; ++o) out[o] = static_cast<float>(acc[o]) * L.head_scale[o];
}

}  // namespace canopy::nn
