// Float32 reference engine: plain loops, layer by layer, tower by tower (the yardstick).
#include "nn/engine/engine.hpp"
#include "nn/engine/engine_internal.hpp"
#include "nn/engine/reference/reference_ops.hpp"

namespace canopy::nn {

Status<EngineError> FloatEngine::prepare(const format::ModelView& model, std::span<std::byte> arena) {
  model_ = nullptr;
  if (model.kind != format::ModelKind::float32 || model.preset == nullptr) {
    return engine_fail(EngineErrorCode::wrong_kind, "float engine needs a float32 model");
  }
  if (auto s = check_arena(arena, float_arena_bytes(*model.preset)); !s) return s;
  model_ = &model;
  arena_ = arena;
  return {};
}

Status<EngineError> FloatEngine::run(const ImageView& image, Outputs& out) {
  if (model_ == nullptr) return engine_fail(EngineErrorCode::not_prepared, "prepare() first");
  const Preset& p = *model_->preset;
  if (auto s = check_image(p, image); !s) return s;
  const ArenaPlan plan = plan_unfused(p, sizeof(float), false);
  float* input = region_ptr<float>(arena_, plan.input);
  float* a = region_ptr<float>(arena_, plan.slot_a);
  float* b = region_ptr<float>(arena_, plan.slot_b);
  const Shape3 in_shape = input_shape(p);
  for (int64_t i = 0; i < in_shape.count(); ++i) {
    input[i] = static_cast<float>(image.bgr[i]) - model_->input_mean;
  }
  auto observe = [&](int t, int l, const char* stage, const float* d, Shape3 s) {
    if (observer_ != nullptr) observer_(observer_ctx_, {t, l, stage, d, 0, s, 0.0f, 0});
  };
  for (int t = 0; t < kTowerCount; ++t) {
    const float* cur = input;
    for (int l = 0; l < kConvCount; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      const format::LayerTensors& lt = model_->layers[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)];
      ref::conv_reference_f32(s.in, cur, s.out_channels, lt.weight.f32(), lt.bias.f32(), a);
      ref::relu_reference_f32(a, s.conv_out.count());
      observe(t, l, "conv", a, s.conv_out);
      ref::maxpool_reference_f32(s.conv_out, a, b);
      observe(t, l, "out", b, s.out);
      cur = b;
    }
    // fc1: B -> A, fc2: A -> B, fc3: B -> A, head: A -> outputs.
    float* dst = a;
    for (int l = kConvCount; l < kLayersPerTower; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      const format::LayerTensors& lt = model_->layers[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)];
      float head_out[kOutputCount];
      float* o = s.kind == LayerKind::head ? head_out : dst;
      ref::dense_reference_f32(s.depth, cur, s.out_channels, lt.weight.f32(), lt.bias.f32(), o);
      if (s.kind == LayerKind::head) {
        observe(t, l, "out", o, s.out);
        for (int h = 0; h < s.out_channels; ++h) {
          out[static_cast<std::size_t>(kTowerFirstOutput[static_cast<std::size_t>(t)] + h)] = o[h];
        }
      } else {
        ref::relu_reference_f32(o, s.out_channels);
        observe(t, l, "out", o, s.out);
        cur = o;
        dst = (dst == a) ? b : a;
      }
    }
  }
  return {};
}

}  // namespace canopy::nn
