// Owned float / int8 models: random generation, DESIGN §7 quantisation, encoding to files.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <random>

#include "nn/tools/tools.hpp"

namespace canopy::nn::tools {
namespace {

using format::DType;
using format::QuantKind;
using format::TensorSource;

constexpr float kInt8Span = 255.0f;
constexpr int32_t kWeightMax = 127;

std::array<uint32_t, format::kMaxRank> weight_shape(const LayerSpec& s) {
  std::array<uint32_t, format::kMaxRank> sh{};
  for (int k = 0; k < s.weight_rank; ++k)
    sh[static_cast<std::size_t>(k)] = static_cast<uint32_t>(s.weight_shape[static_cast<std::size_t>(k)]);
  return sh;
}

std::string name_of(int t, int l, const char* suffix) {
  std::array<char, format::kNameBytes> buf{};
  return std::string(format::tensor_name(buf, t, l, suffix));
}

std::vector<std::byte> encode_desc(const Preset& p, format::ModelKind kind,
                                   const std::vector<TensorSource>& ts) {
  format::ModelDesc d{&p, kind, kInputMean, std::span<const TensorSource>(ts)};
  std::vector<std::byte> out(format::encoded_size(d));
  auto s = format::encode(d, out);
  CANOPY_ASSERT(s.has_value());
  return out;
}

}  // namespace

void AlignedBytes::Free::operator()(std::byte* p) const { std::free(p); }

AlignedBytes::AlignedBytes(std::size_t n) : size_(n) {
  const std::size_t rounded = (n + kArenaAlignment - 1) / kArenaAlignment * kArenaAlignment;
  ptr_.reset(static_cast<std::byte*>(std::aligned_alloc(kArenaAlignment, rounded ? rounded : kArenaAlignment)));
  if (ptr_) std::memset(ptr_.get(), 0, rounded ? rounded : kArenaAlignment);
}

AlignedBytes to_aligned(std::span<const std::byte> bytes) {
  AlignedBytes a(bytes.size());
  if (!bytes.empty()) std::memcpy(a.data(), bytes.data(), bytes.size());
  return a;
}

FloatModel random_float_model(const Preset& p, uint32_t seed) {
  FloatModel m;
  m.preset = &p;
  std::mt19937 rng(seed);
  for (int t = 0; t < kTowerCount; ++t) {
    for (int l = 0; l < kLayersPerTower; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      const float stddev = std::sqrt(2.0f / static_cast<float>(s.depth));
      std::normal_distribution<float> wd(0.0f, stddev);
      std::normal_distribution<float> bd(0.0f, 0.05f);
      auto& w = m.weight[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)];
      auto& b = m.bias[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)];
      w.resize(static_cast<std::size_t>(s.weight_count()));
      b.resize(static_cast<std::size_t>(s.bias_count()));
      for (float& v : w) v = wd(rng);
      for (float& v : b) v = bd(rng);
    }
  }
  return m;
}

Int8Model random_int8_model(const Preset& p, uint32_t seed) {
  Int8Model m;
  m.preset = &p;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.5f, 1.5f);
  std::uniform_real_distribution<float> neg(0.0f, 0.3f);
  // Real-valued rms of the tensor entering each layer (He-like propagation, see docs/nn.md).
  constexpr float kInputRms = 124.0f;     // uniform pixels minus the mean
  constexpr float kPoolGain = 1.5f;       // max of 4 lifts the rms
  constexpr float kRangeSigmas = 0.8f;    // output range (some values clamp at 127)
  constexpr float kHeGain = 2.46f;        // sqrt(2) / std(U[-127,127]) * 127
  m.input_scale = 1.0f;
  m.input_zp = -100;
  for (int t = 0; t < kTowerCount; ++t) {
    float s_in = m.input_scale;
    float rms = kInputRms;
    for (int l = 0; l < kLayersPerTower; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      const auto ts = static_cast<std::size_t>(t);
      const auto ls = static_cast<std::size_t>(l);
      auto& w = m.weight[ts][ls];
      auto& b = m.bias[ts][ls];
      auto& ws = m.weight_scale[ts][ls];
      w.resize(static_cast<std::size_t>(s.weight_count()));
      b.resize(static_cast<std::size_t>(s.bias_count()));
      ws.resize(static_cast<std::size_t>(s.out_channels));
      // Weights: a plain 64-bit LCG (std distributions are slow in Debug for 43 M values).
      uint64_t lcg = (static_cast<uint64_t>(rng()) << 32) | rng();
      for (int8_t& v : w) {
        lcg = lcg * 6364136223846793005ULL + 1442695040888963407ULL;
        v = static_cast<int8_t>(static_cast<int>((lcg >> 33) % 255u) - kWeightMax);
      }
      const float base = kHeGain / (127.0f * std::sqrt(static_cast<float>(s.depth)));
      for (std::size_t c = 0; c < ws.size(); ++c) {
        ws[c] = base * u(rng);
        const float bias_real = 0.3f * rms * (u(rng) - 1.0f);
        b[c] = static_cast<int32_t>(std::lround(bias_real / (s_in * ws[c])));
      }
      float out_rms = rms * std::sqrt(2.0f) * 0.7f;
      if (s.kind == LayerKind::conv_relu_pool) out_rms *= kPoolGain;
      if (s.kind != LayerKind::head) {
        const float hi = kRangeSigmas * out_rms;
        const float lo = -neg(rng) * hi;
        activation_quant({lo, hi}, m.out_scale[ts][ls], m.out_zp[ts][ls]);
        s_in = m.out_scale[ts][ls];
      }
      rms = out_rms;
    }
  }
  return m;
}

void activation_quant(Range r, float& scale, int32_t& zp) {
  const float lo = std::min(r.min, 0.0f);
  const float hi = std::max(r.max, 0.0f);
  scale = (hi - lo) / kInt8Span;
  if (!(scale > 0.0f) || !std::isfinite(scale)) scale = 1.0f;
  const long z = std::lround(-128.0f - lo / scale);
  zp = static_cast<int32_t>(std::clamp(z, -128L, 127L));
}

Int8Model quantize_model(const FloatModel& fm, const ActivationRanges& ranges) {
  Int8Model m;
  m.preset = fm.preset;
  const Preset& p = *fm.preset;
  activation_quant(ranges.input, m.input_scale, m.input_zp);
  for (int t = 0; t < kTowerCount; ++t) {
    const auto ts = static_cast<std::size_t>(t);
    float s_in = m.input_scale;
    for (int l = 0; l < kLayersPerTower; ++l) {
      const auto ls = static_cast<std::size_t>(l);
      const LayerSpec s = layer_spec(p, t, l);
      const std::vector<float>& w = fm.weight[ts][ls];
      const std::vector<float>& b = fm.bias[ts][ls];
      auto& qw = m.weight[ts][ls];
      auto& qb = m.bias[ts][ls];
      auto& ws = m.weight_scale[ts][ls];
      qw.resize(w.size());
      qb.resize(b.size());
      ws.resize(static_cast<std::size_t>(s.out_channels));
      const auto depth = static_cast<std::size_t>(s.depth);
      for (std::size_t c = 0; c < ws.size(); ++c) {
        float mx = 0.0f;
        for (std::size_t k = 0; k < depth; ++k) mx = std::max(mx, std::fabs(w[c * depth + k]));
        const float sc = mx > 0.0f ? mx / static_cast<float>(kWeightMax) : 1.0f;
        ws[c] = sc;
        for (std::size_t k = 0; k < depth; ++k) {
          const long q = std::lround(w[c * depth + k] / sc);
          qw[c * depth + k] = static_cast<int8_t>(std::clamp(q, -127L, 127L));
        }
        const double bs = static_cast<double>(s_in) * static_cast<double>(sc);
        const double bq = std::round(static_cast<double>(b[c]) / bs);
        qb[c] = static_cast<int32_t>(std::clamp(bq, -2147483647.0, 2147483647.0));
      }
      if (s.kind != LayerKind::head) {
        activation_quant(ranges.layer[ts][ls], m.out_scale[ts][ls], m.out_zp[ts][ls]);
        s_in = m.out_scale[ts][ls];
      }
    }
  }
  return m;
}

std::vector<std::byte> encode_float_model(const FloatModel& m) {
  const Preset& p = *m.preset;
  std::vector<std::string> names;
  names.reserve(kTowerCount * kLayersPerTower * 2);
  std::vector<TensorSource> ts;
  for (int t = 0; t < kTowerCount; ++t) {
    for (int l = 0; l < kLayersPerTower; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      names.push_back(name_of(t, l, "weight"));
      TensorSource w{names.back(), DType::f32, s.weight_rank, weight_shape(s),
                     m.weight[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)].data()};
      ts.push_back(w);
      names.push_back(name_of(t, l, "bias"));
      TensorSource b{names.back(), DType::f32, 1, {static_cast<uint32_t>(s.out_channels), 0, 0, 0},
                     m.bias[static_cast<std::size_t>(t)][static_cast<std::size_t>(l)].data()};
      ts.push_back(b);
    }
  }
  return encode_desc(p, format::ModelKind::float32, ts);
}

std::vector<std::byte> encode_int8_model(const Int8Model& m) {
  const Preset& p = *m.preset;
  std::vector<std::string> names;
  names.reserve(kTowerCount * kLayersPerTower * 3 + 1);
  std::vector<std::vector<int32_t>> zeros;
  zeros.reserve(kTowerCount * kLayersPerTower);
  std::vector<TensorSource> ts;
  const Shape3 in = input_shape(p);
  names.emplace_back("input");
  TensorSource ti{names.back(), DType::none, 3,
                  {static_cast<uint32_t>(in.h), static_cast<uint32_t>(in.w), static_cast<uint32_t>(in.c), 0},
                  nullptr, QuantKind::per_tensor, 0, &m.input_scale, &m.input_zp, 1};
  ts.push_back(ti);
  for (int t = 0; t < kTowerCount; ++t) {
    const auto tsz = static_cast<std::size_t>(t);
    for (int l = 0; l < kLayersPerTower; ++l) {
      const auto ls = static_cast<std::size_t>(l);
      const LayerSpec s = layer_spec(p, t, l);
      zeros.emplace_back(static_cast<std::size_t>(s.out_channels), 0);
      names.push_back(name_of(t, l, "weight"));
      TensorSource w{names.back(), DType::i8, s.weight_rank, weight_shape(s), m.weight[tsz][ls].data(),
                     QuantKind::per_channel, 0, m.weight_scale[tsz][ls].data(), zeros.back().data(),
                     static_cast<uint32_t>(s.out_channels)};
      ts.push_back(w);
      names.push_back(name_of(t, l, "bias"));
      TensorSource b{names.back(), DType::i32, 1, {static_cast<uint32_t>(s.out_channels), 0, 0, 0},
                     m.bias[tsz][ls].data()};
      ts.push_back(b);
      if (s.kind != LayerKind::head) {
        names.push_back(name_of(t, l, "out"));
        std::array<uint32_t, format::kMaxRank> sh{};
        int rank = 1;
        if (s.kind == LayerKind::conv_relu_pool) {
          sh = {static_cast<uint32_t>(s.out.h), static_cast<uint32_t>(s.out.w), static_cast<uint32_t>(s.out.c), 0};
          rank = 3;
        } else {
          sh[0] = static_cast<uint32_t>(s.out_channels);
        }
        TensorSource o{names.back(), DType::none, rank, sh, nullptr, QuantKind::per_tensor, 0,
                       &m.out_scale[tsz][ls], &m.out_zp[tsz][ls], 1};
        ts.push_back(o);
      }
    }
  }
  return encode_desc(p, format::ModelKind::int8, ts);
}

}  // namespace canopy::nn::tools

namespace canopy::nn::tools {

void RangeCollector::add_image(const ImageView& img, float mean) {
  const int64_t n = int64_t{img.h} * img.w * kInputChannels;
  for (int64_t i = 0; i < n; ++i) {
    const float v = static_cast<float>(img.bgr[i]) - mean;
    if (!seen_input) {
      ranges.input = {v, v};
      seen_input = true;
    }
    ranges.input.min = std::min(ranges.input.min, v);
    ranges.input.max = std::max(ranges.input.max, v);
  }
}

void RangeCollector::observe(void* ctx, const LayerObservation& obs) {
  auto* self = static_cast<RangeCollector*>(ctx);
  if (obs.dtype != 0 || obs.tower < 0 || obs.layer < 0 || obs.layer >= kLayersPerTower - 1) return;
  const bool conv = obs.layer < kConvCount;
  if (conv != (std::strcmp(obs.stage, "conv") == 0)) return;  // conv: pre-pool; dense: "out"
  const auto t = static_cast<std::size_t>(obs.tower);
  const auto l = static_cast<std::size_t>(obs.layer);
  const auto* d = static_cast<const float*>(obs.data);
  Range& r = self->ranges.layer[t][l];
  for (int64_t i = 0; i < obs.shape.count(); ++i) {
    if (!self->seen[t][l]) {
      r = {d[i], d[i]};
      self->seen[t][l] = true;
    }
    r.min = std::min(r.min, d[i]);
    r.max = std::max(r.max, d[i]);
  }
}

}  // namespace canopy::nn::tools
