// Engines: optimised int8 == int8 reference bit for bit (random models and frames, both
// presets), every layer's tensor == the reference's, sliced == one-shot, float reference
// behaviour, prepare/run errors. Built three times: against the AVX2 kernels (nn_engine_test),
// the portable ones (nn_engine_portable_test) and the Cortex-M4 family's with C versions of
// the DSP instructions (nn_engine_cortexm4_test).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <string_view>

#include "nn/engine/engine.hpp"
#include "nn/engine/optimised/optimised_ops.hpp"
#include "nn/engine/reference/reference_ops.hpp"
#include "nn/tools/tools.hpp"

using namespace canopy::nn;

namespace {

tools::Image random_image(const Preset& p, uint32_t seed) {
  tools::Image img;
  img.h = p.input_h;
  img.w = p.input_w;
  img.bgr.resize(static_cast<std::size_t>(input_shape(p).count()));
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> d(0, 255);
  // Smooth gradient + noise: closer to camera frames than white noise.
  for (int y = 0; y < img.h; ++y)
    for (int x = 0; x < img.w; ++x)
      for (int c = 0; c < 3; ++c) {
        const int base = (x * 255 / img.w + y * 128 / img.h + c * 60 + static_cast<int>(seed) * 37) % 256;
        const int v = (base * 3 + d(rng)) / 4;
        img.bgr[(static_cast<std::size_t>(y) * img.w + x) * 3 + c] = static_cast<uint8_t>(v);
      }
  return img;
}

struct Loaded {
  tools::AlignedBytes file;
  format::ModelView view;
};

Loaded load(const std::vector<std::byte>& bytes, const Preset& p) {
  Loaded l{tools::to_aligned(bytes), {}};
  auto r = format::decode(l.file.span(), p);
  EXPECT_TRUE(r.has_value()) << (r ? "" : r.error().what());
  if (r) l.view = *r;
  return l;
}

bool same_bits(const Outputs& a, const Outputs& b) { return std::memcmp(a.data(), b.data(), sizeof(Outputs)) == 0; }

std::string show(const Outputs& o) {
  std::string s;
  for (float v : o) s += std::to_string(v) + " ";
  return s;
}

void expect_optimised_matches_reference(const Preset& p, uint32_t seed, int images) {
  const Loaded m = load(tools::encode_int8_model(tools::random_int8_model(p, seed)), p);
  tools::AlignedBytes ref_arena(Int8ReferenceEngine::arena_bytes(p));
  tools::AlignedBytes opt_arena(Int8Engine::arena_bytes(p));
  Int8ReferenceEngine ref;
  Int8Engine opt;
  ASSERT_TRUE(ref.prepare(m.view, ref_arena.span()).has_value());
  ASSERT_TRUE(opt.prepare(m.view, opt_arena.span()).has_value());
  Outputs first{};
  bool varied = false;
  for (int i = 0; i < images; ++i) {
    const tools::Image img = random_image(p, seed * 100 + static_cast<uint32_t>(i));
    Outputs a{};
    Outputs b{};
    ASSERT_TRUE(ref.run(img.view(), a).has_value());
    ASSERT_TRUE(opt.run(img.view(), b).has_value());
    EXPECT_TRUE(same_bits(a, b)) << "seed " << seed << " image " << i << "\nref " << show(a)
                                 << "\nopt " << show(b);
    if (i == 0) {
      first = a;
    } else {
      varied = varied || !same_bits(first, a);
    }
  }
  // Honest check: the random model must not collapse every frame to the same outputs.
  if (images > 1) {
    EXPECT_TRUE(varied) << "degenerate random model (all outputs equal)";
  }
}

}  // namespace

TEST(NnEngine, OptimisedInt8MatchesReferenceOnRandomF405Models) {
  for (uint32_t seed = 1; seed <= 4; ++seed) expect_optimised_matches_reference(kPresetF405, seed, 3);
}

TEST(NnEngine, OptimisedInt8MatchesReferenceOnPaperPreset) {
  expect_optimised_matches_reference(kPresetPaper, 11, 1);
}

// Every observed tensor (input, each layer's "out", the heads' "acc") as bytes, in order.
struct Tensors {
  std::vector<std::string> names;
  std::vector<std::vector<uint8_t>> bytes;
  static void observe(void* ctx, const LayerObservation& o) {
    if (std::strcmp(o.stage, "conv") == 0) return;  // the reference's pre-pool tensor
    auto* t = static_cast<Tensors*>(ctx);
    const std::size_t n = static_cast<std::size_t>(o.shape.count()) * (o.dtype == 2 ? 4u : 1u);
    const auto* d = static_cast<const uint8_t*>(o.data);
    t->names.push_back(std::to_string(o.tower) + "." + std::to_string(o.layer) + "." + o.stage);
    t->bytes.emplace_back(d, d + n);
  }
};

// Both engines' layer tensors on one frame; expects the same sequence, byte for byte.
void expect_every_layer_matches(const tools::Int8Model& im, uint32_t image_seed) {
  const Preset& p = kPresetF405;
  const Loaded m = load(tools::encode_int8_model(im), p);
  tools::AlignedBytes ref_arena(Int8ReferenceEngine::arena_bytes(p));
  tools::AlignedBytes opt_arena(Int8Engine::arena_bytes(p));
  Int8ReferenceEngine ref;
  Int8Engine opt;
  ASSERT_TRUE(ref.prepare(m.view, ref_arena.span()).has_value());
  ASSERT_TRUE(opt.prepare(m.view, opt_arena.span()).has_value());
  Tensors a;
  Tensors b;
  ref.set_observer(&Tensors::observe, &a);
  opt.set_observer(&Tensors::observe, &b);
  const tools::Image img = random_image(p, image_seed);
  Outputs oa{};
  Outputs ob{};
  ASSERT_TRUE(ref.run(img.view(), oa).has_value());
  ASSERT_TRUE(opt.run(img.view(), ob).has_value());
  // input + 2 towers x (6 layers + head)
  ASSERT_EQ(a.names.size(), 1u + kTowerCount * kLayersPerTower);
  ASSERT_EQ(a.names, b.names);
  for (std::size_t i = 0; i < a.names.size(); ++i) {
    EXPECT_TRUE(a.bytes[i] == b.bytes[i]) << a.names[i] << " differs (" << Int8Engine::kernels() << ")";
    // Not a saturated or constant tensor: at least 8 distinct bytes in every conv output.
    if (a.bytes[i].size() < 256) continue;
    std::array<bool, 256> seen{};
    for (uint8_t v : a.bytes[i]) seen[v] = true;
    EXPECT_GE(std::count(seen.begin(), seen.end(), true), 8) << a.names[i];
  }
  EXPECT_TRUE(same_bits(oa, ob));
}

TEST(NnEngine, EveryLayerOutputMatchesReference) {
  for (uint32_t seed = 1; seed <= 2; ++seed) expect_every_layer_matches(tools::random_int8_model(kPresetF405, seed), seed);
}

// One fused conv row of the build's kernels against reference conv + max-pool on a small
// layer, with per-channel shifts from -1 to +30 (30: x << 30 wraps for |x| >= 2, which the
// reference reproduces, so a kernel that pooled before requantising would differ there).
void expect_conv_row_matches_reference(int cin, const std::array<int32_t, 4>& shifts) {
  constexpr int kCout = 4;
  const Shape3 in{7, 9, cin};
  const Shape3 conv{in.h - 2, in.w - 2, kCout};
  const Shape3 pooled{conv.h / 2, conv.w / 2, kCout};
  const LayerSpec s{LayerKind::conv_relu_pool, in, conv, pooled, kCout, 9 * cin, {kCout, 3, 3, cin}, 4};
  std::mt19937 rng(static_cast<uint32_t>(cin * 100 + shifts[0]));
  const int32_t zp_in = -7;
  std::vector<int8_t> x(static_cast<std::size_t>(in.count()));
  for (int8_t& v : x) v = static_cast<int8_t>(zp_in + static_cast<int>(rng() % 7) - 3);
  std::vector<int8_t> w(static_cast<std::size_t>(kCout * s.depth));
  for (int8_t& v : w) v = static_cast<int8_t>(static_cast<int>(rng() % 5) - 2);
  const std::array<int32_t, kCout> bias = {5, -9, 0, 13};
  const std::array<int32_t, kCout> mult = {1 << 30, 1518500250, 1 << 30, 2000000000};
  const int32_t zp_out = -20;
  const ref::RequantParams rq{zp_in, zp_out, mult.data(), shifts.data(), zp_out, 127};
  std::vector<int8_t> conv_ref(static_cast<std::size_t>(conv.count()));
  std::vector<int8_t> want(static_cast<std::size_t>(pooled.count()));
  ref::conv_reference_int8(rq, in, x.data(), kCout, w.data(), bias.data(), conv_ref.data());
  ref::maxpool_reference_int8(conv, conv_ref.data(), want.data());
  tools::AlignedBytes scratch(conv_scratch_bytes(s));
  std::vector<int8_t> got(want.size(), 0);
  const opt::Requant q{bias.data(), mult.data(), shifts.data(), zp_out, zp_out, 127};
  for (int r = 0; r < pooled.h; ++r) {
    for (int part = 0; part < opt::conv_row_parts(s); ++part) {
      opt::conv_pool_row_optimised_int8(s, x.data(), zp_in, w.data(), q, r, part, 1,
                                        scratch.span().data(), got.data());
    }
  }
  EXPECT_EQ(got, want) << "cin " << cin << " shifts " << shifts[0] << " " << shifts[1] << " ("
                       << Int8Engine::kernels() << ")";
  std::array<bool, 256> seen{};
  for (int8_t v : want) seen[static_cast<uint8_t>(v)] = true;
  EXPECT_GE(std::count(seen.begin(), seen.end(), true), 4) << "degenerate layer";
}

TEST(NnEngine, ConvRowMatchesReferenceWithLeftAndRightShifts) {
  for (int cin : {3, 16}) {
    expect_conv_row_matches_reference(cin, {-1, 0, -3, -1});  // pool before requantising
    expect_conv_row_matches_reference(cin, {2, 1, 0, -1});    // left shifts
    expect_conv_row_matches_reference(cin, {30, 3, -2, 30});  // left shifts that wrap
  }
}

TEST(NnEngine, SlicedExecutionEqualsOneShot) {
  const Preset& p = kPresetF405;
  const Loaded m = load(tools::encode_int8_model(tools::random_int8_model(p, 5)), p);
  tools::AlignedBytes arena(Int8Engine::arena_bytes(p));
  Int8Engine eng;
  ASSERT_TRUE(eng.prepare(m.view, arena.span()).has_value());
  const tools::Image img = random_image(p, 9);
  Outputs one{};
  ASSERT_TRUE(eng.run(img.view(), one).has_value());
  for (uint64_t budget : {uint64_t{1}, uint64_t{20'000}, uint64_t{300'000}, eng.max_unit_macs()}) {
    ASSERT_TRUE(eng.start(img.view()).has_value());
    int steps = 0;
    uint64_t total = 0;
    while (true) {
      auto r = eng.step(budget);
      ASSERT_TRUE(r.has_value());
      ++steps;
      total += r->macs;
      // A step stays within its budget unless a single unit is larger.
      EXPECT_LE(r->macs, std::max(budget, eng.max_unit_macs()));
      if (r->done) break;
      ASSERT_LT(steps, 100000);
    }
    EXPECT_GT(steps, 1) << "budget " << budget;
    EXPECT_LE(total, static_cast<uint64_t>(preset_macs(p)));
    EXPECT_TRUE(same_bits(one, eng.outputs())) << "budget " << budget;
  }
}

// With the Cortex-M4 kernels the frame is quantised by step() units of 8 rows (position layer
// -1) and a dense input is widened in parts, each its own unit; with the host kernels start()
// quantises it all and widening is one unit. One unit per step(0) either way, and the result
// is the one-shot result. The frame is read until the quantisation's last unit: a caller must
// keep it unchanged until step() reports done (here, scribbling on it after the job's
// quantisation units changes nothing).
TEST(NnEngine, QuantisationAndWideningUnitsFollowTheKernelFamily) {
  const Preset& p = kPresetF405;
  const Loaded m = load(tools::encode_int8_model(tools::random_int8_model(p, 7)), p);
  tools::AlignedBytes arena(Int8Engine::arena_bytes(p));
  Int8Engine eng;
  ASSERT_TRUE(eng.prepare(m.view, arena.span()).has_value());
  const tools::Image img = random_image(p, 3);
  Outputs one{};
  ASSERT_TRUE(eng.run(img.view(), one).has_value());
  const bool m4 = std::string_view(Int8Engine::kernels()) == "cortex-m4";
  tools::Image copy = img;
  ASSERT_TRUE(eng.start(copy.view()).has_value());
  int input_units = 0;
  int fc1_units = 0;
  while (eng.position().layer == -1) {
    EXPECT_EQ(eng.position().unit, input_units);
    auto r = eng.step(0);
    ASSERT_TRUE(r.has_value());
    EXPECT_EQ(r->macs, 0u);
    ++input_units;
    ASSERT_LT(input_units, 100);
  }
  EXPECT_EQ(input_units, m4 ? (p.input_h + 7) / 8 : 0);
  std::fill(copy.bgr.begin(), copy.bgr.end(), uint8_t{0x5A});   // read no more
  while (true) {
    const Int8Engine::Position at = eng.position();
    auto r = eng.step(0);
    ASSERT_TRUE(r.has_value());
    if (at.tower == 0 && at.layer == 3) ++fc1_units;
    if (r->done) break;
  }
  const LayerSpec fc1 = layer_spec(p, 0, 3);
  ASSERT_EQ(fc1.kind, LayerKind::dense_relu);
  const int blocks = (fc1.out_channels + 3) / 4;
  EXPECT_EQ(fc1_units, blocks + (m4 ? (fc1.depth + 767) / 768 : 1));
  EXPECT_TRUE(same_bits(one, eng.outputs()));
}

TEST(NnEngine, InterleavedFramesDoNotLeakState) {
  // A job restarted mid-way on another frame gives that frame's one-shot result.
  const Preset& p = kPresetF405;
  const Loaded m = load(tools::encode_int8_model(tools::random_int8_model(p, 6)), p);
  tools::AlignedBytes arena(Int8Engine::arena_bytes(p));
  Int8Engine eng;
  ASSERT_TRUE(eng.prepare(m.view, arena.span()).has_value());
  const tools::Image a = random_image(p, 1);
  const tools::Image b = random_image(p, 2);
  Outputs ob{};
  ASSERT_TRUE(eng.run(b.view(), ob).has_value());
  ASSERT_TRUE(eng.start(a.view()).has_value());
  for (int i = 0; i < 10; ++i) ASSERT_TRUE(eng.step(50'000).has_value());
  Outputs again{};
  ASSERT_TRUE(eng.run(b.view(), again).has_value());
  EXPECT_TRUE(same_bits(ob, again));
}

TEST(NnEngine, StepWithoutStartIsAnError) {
  const Preset& p = kPresetF405;
  const Loaded m = load(tools::encode_int8_model(tools::random_int8_model(p, 1)), p);
  tools::AlignedBytes arena(Int8Engine::arena_bytes(p));
  Int8Engine eng;
  EXPECT_EQ(eng.step(1).error().code, EngineErrorCode::not_prepared);
  ASSERT_TRUE(eng.prepare(m.view, arena.span()).has_value());
  EXPECT_EQ(eng.step(1).error().code, EngineErrorCode::not_started);
}

TEST(NnEngine, WrongImageSizeArenaAndKindAreRejected) {
  const Preset& p = kPresetF405;
  const Loaded m = load(tools::encode_int8_model(tools::random_int8_model(p, 1)), p);
  tools::AlignedBytes arena(Int8Engine::arena_bytes(p));
  Int8Engine eng;
  auto small = eng.prepare(m.view, arena.span().first(Int8Engine::arena_bytes(p) - 64));
  ASSERT_FALSE(small.has_value());
  EXPECT_EQ(small.error().code, EngineErrorCode::arena_too_small);
  ASSERT_TRUE(eng.prepare(m.view, arena.span()).has_value());
  tools::Image img = random_image(kPresetPaper, 1);
  auto bad = eng.start(img.view());
  ASSERT_FALSE(bad.has_value());
  EXPECT_EQ(bad.error().code, EngineErrorCode::bad_image);
  EXPECT_NE(std::strstr(bad.error().what(), "64x64"), nullptr) << bad.error().what();
  FloatEngine fe;
  tools::AlignedBytes farena(FloatEngine::arena_bytes(p));
  auto kind = fe.prepare(m.view, farena.span());
  ASSERT_FALSE(kind.has_value());
  EXPECT_EQ(kind.error().code, EngineErrorCode::wrong_kind);
}

TEST(NnEngine, AccumulatorThatCouldOverflowIsRejected) {
  tools::Int8Model im = tools::random_int8_model(kPresetF405, 3);
  im.bias[0][3][7] = INT32_MAX - 10;
  const Loaded m = load(tools::encode_int8_model(im), kPresetF405);
  tools::AlignedBytes arena(Int8Engine::arena_bytes(kPresetF405));
  Int8Engine eng;
  auto r = eng.prepare(m.view, arena.span());
  ASSERT_FALSE(r.has_value());
  EXPECT_EQ(r.error().code, EngineErrorCode::accumulator_overflow);
  EXPECT_NE(std::strstr(r.error().what(), "pos.fc1 channel 7"), nullptr) << r.error().what();
}

TEST(NnEngine, FloatHeadsReturnTheirBiasWhenWeightsAreZero) {
  tools::FloatModel fm = tools::random_float_model(kPresetF405, 4);
  for (int t = 0; t < kTowerCount; ++t)
    for (float& w : fm.weight[static_cast<std::size_t>(t)][6]) w = 0.0f;
  const Loaded m = load(tools::encode_float_model(fm), kPresetF405);
  tools::AlignedBytes arena(FloatEngine::arena_bytes(kPresetF405));
  FloatEngine fe;
  ASSERT_TRUE(fe.prepare(m.view, arena.span()).has_value());
  Outputs o{};
  ASSERT_TRUE(fe.run(random_image(kPresetF405, 3).view(), o).has_value());
  for (int i = 0; i < kOutputCount; ++i) {
    const int t = i < 3 ? 0 : 1;
    EXPECT_EQ(o[static_cast<std::size_t>(i)],
              fm.bias[static_cast<std::size_t>(t)][6][static_cast<std::size_t>(i - kTowerFirstOutput[static_cast<std::size_t>(t)])]);
  }
}

TEST(NnEngine, FloatFc1ReadsTheFlattenInHwcOrder) {
  // Single-feature probe: the pooled conv3 output at (h, w, c) feeds fc1 input
  // (h * W + w) * C + c. With conv3 weights zero and bias 1 at channel c only, the flattened
  // vector is 1 exactly at indices with channel c (ReLU(1) = 1, pool(1) = 1).
  tools::FloatModel fm = tools::random_float_model(kPresetF405, 4);
  const LayerSpec c3 = layer_spec(kPresetF405, 0, 2);
  const LayerSpec f1 = layer_spec(kPresetF405, 0, 3);
  constexpr int kChannel = 5;
  for (float& w : fm.weight[0][2]) w = 0.0f;
  for (float& b : fm.bias[0][2]) b = 0.0f;
  fm.bias[0][2][kChannel] = 1.0f;
  // fc1 row 0 sums the inputs whose index % C == kChannel; every other row is 0.
  for (float& w : fm.weight[0][3]) w = 0.0f;
  for (float& b : fm.bias[0][3]) b = 0.0f;
  for (int i = 0; i < f1.depth; ++i)
    if (i % c3.out.c == kChannel) fm.weight[0][3][static_cast<std::size_t>(i)] = 1.0f;
  // fc2, fc3, head: pass row 0 through with weight 1.
  for (int l = 4; l < kLayersPerTower; ++l) {
    for (float& w : fm.weight[0][static_cast<std::size_t>(l)]) w = 0.0f;
    for (float& b : fm.bias[0][static_cast<std::size_t>(l)]) b = 0.0f;
    const LayerSpec s = layer_spec(kPresetF405, 0, l);
    for (int o = 0; o < s.out_channels; ++o) fm.weight[0][static_cast<std::size_t>(l)][static_cast<std::size_t>(o) * s.depth] = 1.0f;
  }
  const Loaded m = load(tools::encode_float_model(fm), kPresetF405);
  tools::AlignedBytes arena(FloatEngine::arena_bytes(kPresetF405));
  FloatEngine fe;
  ASSERT_TRUE(fe.prepare(m.view, arena.span()).has_value());
  Outputs o{};
  ASSERT_TRUE(fe.run(random_image(kPresetF405, 3).view(), o).has_value());
  EXPECT_EQ(o[0], static_cast<float>(c3.out.h * c3.out.w));  // 36 ones summed
}

TEST(NnEngine, QuantisedF405ModelTracksTheFloatModel) {
  // quantize_model from calibration ranges: int8 outputs stay close to float outputs.
  const Preset& p = kPresetF405;
  const tools::FloatModel fm = tools::random_float_model(p, 21);
  const Loaded fmod = load(tools::encode_float_model(fm), p);
  tools::AlignedBytes farena(FloatEngine::arena_bytes(p));
  FloatEngine fe;
  ASSERT_TRUE(fe.prepare(fmod.view, farena.span()).has_value());
  tools::RangeCollector rc;
  fe.set_observer(&tools::RangeCollector::observe, &rc);
  std::vector<Outputs> fouts;
  constexpr int kFrames = 4;
  for (int i = 0; i < kFrames; ++i) {
    const tools::Image img = random_image(p, 40 + static_cast<uint32_t>(i));
    rc.add_image(img.view());
    Outputs o{};
    ASSERT_TRUE(fe.run(img.view(), o).has_value());
    fouts.push_back(o);
  }
  const Loaded qmod = load(tools::encode_int8_model(tools::quantize_model(fm, rc.ranges)), p);
  tools::AlignedBytes qarena(Int8Engine::arena_bytes(p));
  Int8Engine qe;
  ASSERT_TRUE(qe.prepare(qmod.view, qarena.span()).has_value());
  for (int k = 0; k < kOutputCount; ++k) {
    float lo = fouts[0][static_cast<std::size_t>(k)];
    float hi = lo;
    for (const Outputs& o : fouts) {
      lo = std::min(lo, o[static_cast<std::size_t>(k)]);
      hi = std::max(hi, o[static_cast<std::size_t>(k)]);
    }
    const float scale = std::max(hi - lo, 1e-3f) + std::fabs(hi) + std::fabs(lo);
    for (int i = 0; i < kFrames; ++i) {
      Outputs q{};
      ASSERT_TRUE(qe.run(random_image(p, 40 + static_cast<uint32_t>(i)).view(), q).has_value());
      EXPECT_LE(std::fabs(q[static_cast<std::size_t>(k)] - fouts[static_cast<std::size_t>(i)][static_cast<std::size_t>(k)]),
                0.05f * scale)
          << kOutputNames[static_cast<std::size_t>(k)] << " frame " << i;
    }
  }
}
