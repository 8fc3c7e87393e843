// int8 reference engine: one reference op per layer stage, unfused, tower by tower.
#include "nn/engine/engine.hpp"
#include "nn/engine/engine_internal.hpp"
#include "nn/engine/reference/reference_ops.hpp"

namespace canopy::nn {

Status<EngineError> Int8ReferenceEngine::prepare(const format::ModelView& model,
                                                 std::span<std::byte> arena) {
  model_ = nullptr;
  if (model.kind != format::ModelKind::int8 || model.preset == nullptr) {
    return engine_fail(EngineErrorCode::wrong_kind, "int8 engine needs an int8 model");
  }
  const ArenaPlan plan = plan_unfused(*model.preset, 1, true);
  if (auto s = check_arena(arena, plan.total); !s) return s;
  if (auto s = prepare_int8(model, arena.subspan(plan.quant.offset, plan.quant.bytes), prep_); !s) {
    return s;
  }
  model_ = &model;
  arena_ = arena;
  return {};
}

Status<EngineError> Int8ReferenceEngine::run(const ImageView& image, Outputs& out) {
  if (model_ == nullptr) return engine_fail(EngineErrorCode::not_prepared, "prepare() first");
  const Preset& p = *model_->preset;
  if (auto s = check_image(p, image); !s) return s;
  const ArenaPlan plan = plan_unfused(p, 1, true);
  int8_t* input = region_ptr<int8_t>(arena_, plan.input);
  int8_t* a = region_ptr<int8_t>(arena_, plan.slot_a);
  int8_t* b = region_ptr<int8_t>(arena_, plan.slot_b);
  const Shape3 in_shape = input_shape(p);
  for (int64_t i = 0; i < in_shape.count(); ++i) input[i] = prep_.input_lut[image.bgr[i]];
  auto observe = [&](int t, int l, const char* stage, const void* d, int dtype, Shape3 s,
                     float scale, int32_t zp) {
    if (observer_ != nullptr) observer_(observer_ctx_, {t, l, stage, d, dtype, s, scale, zp});
  };
  observe(-1, -1, "out", input, 1, in_shape, prep_.input_scale, prep_.input_zp);
  for (int t = 0; t < kTowerCount; ++t) {
    const int8_t* cur = input;
    for (int l = 0; l < kConvCount; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      const Int8Layer& L = prep_.layers[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)];
      const ref::RequantParams q{L.input_zp, L.output_zp, L.multiplier, L.shift, L.act_min, L.act_max};
      ref::conv_reference_int8(q, s.in, cur, s.out_channels, L.weight, L.bias, a);
      observe(t, l, "conv", a, 1, s.conv_out, L.output_scale, L.output_zp);
      ref::maxpool_reference_int8(s.conv_out, a, b);
      observe(t, l, "out", b, 1, s.out, L.output_scale, L.output_zp);
      cur = b;
    }
    int8_t* dst = a;
    for (int l = kConvCount; l < kLayersPerTower; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      const Int8Layer& L = prep_.layers[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)];
      if (s.kind == LayerKind::head) {
        int32_t acc[kOutputCount];
        float o[kOutputCount];
        ref::head_reference_int8(L.input_zp, s.depth, cur, s.out_channels, L.weight, L.bias, acc);
        observe(t, l, "acc", acc, 2, s.out, 0.0f, 0);
        dequantize_heads(L, s.out_channels, acc, o);
        for (int h = 0; h < s.out_channels; ++h) {
          out[static_cast<std::size_t>(kTowerFirstOutput[static_cast<std::size_t>(t)] + h)] = o[h];
        }
      } else {
        const ref::RequantParams q{L.input_zp, L.output_zp, L.multiplier, L.shift, L.act_min, L.act_max};
        ref::fully_connected_reference_int8(q, s.depth, cur, s.out_channels, L.weight, L.bias, dst);
        observe(t, l, "out", dst, 1, s.out, L.output_scale, L.output_zp);
        cur = dst;
        dst = (dst == a) ? b : a;
      }
    }
  }
  return {};
}

}  // namespace canopy::nn
