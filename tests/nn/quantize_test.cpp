// nn/quantize: range equalisation keeps the float function and rescales the calibration
// statistics exactly as a fresh calibration of the equalised model sees them; GPTQ rounding
// keeps DESIGN §7's per-channel scales and int8 range and lowers every layer's output error on
// its calibration inputs below nearest rounding's.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "nn/quantize/quantize.hpp"

namespace canopy::nn {
namespace {

namespace fs = std::filesystem;

constexpr int kFrames = 6;
constexpr std::size_t kStatsFrames = 3;
// Debug/ASan builds run Eigen unoptimised: leave fc1 (depth 2304) out of the statistics.
constexpr int kStatsMaxDepth = 300;
constexpr double kEqualizeMax = 16.0;
// float32 sums over up to 2,304 terms, in another order after rescaling: equal to ~1e-4
// relative; a wrong factor anywhere would be off by O(1).
constexpr double kFloatTol = 1e-3;

tools::Image camera_like_image(const Preset& p, uint32_t seed) {
  tools::Image img;
  img.h = p.input_h;
  img.w = p.input_w;
  img.bgr.resize(static_cast<std::size_t>(input_shape(p).count()));
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> noise(0, 255);
  const int bright = static_cast<int>(seed * 53 % 200);
  for (int y = 0; y < img.h; ++y)
    for (int x = 0; x < img.w; ++x)
      for (int c = 0; c < 3; ++c) {
        const int base = (x * 200 / img.w + y * 90 / img.h + c * 40 + bright) % 256;
        img.bgr[(static_cast<std::size_t>(y) * img.w + x) * 3 + c] = static_cast<uint8_t>((base * 3 + noise(rng)) / 4);
      }
  return img;
}

struct Fixture {
  const Preset& p = kPresetF405;
  fs::path dir;
  tools::FloatModel fm;
  quantize::LoadedModel model;
  quantize::FrameSource frames;
  std::vector<std::size_t> rows;

  explicit Fixture(uint32_t seed) : fm(tools::random_float_model(kPresetF405, seed)) {
    dir = fs::temp_directory_path() / ("nn_quantize_test_" + std::to_string(seed) + "_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()));
    fs::create_directories(dir);
    std::string err;
    for (int i = 0; i < kFrames; ++i) {
      const auto bytes = tools::encode_ppm(camera_like_image(p, seed * 100 + static_cast<uint32_t>(i)));
      char name[32];
      std::snprintf(name, sizeof name, "%03d.ppm", i);
      EXPECT_TRUE(tools::write_file((dir / name).string(), bytes, err)) << err;
    }
    EXPECT_TRUE(frames.open(dir.string(), p.input_h, p.input_w, err)) << err;
    rows = quantize::spread_rows(frames.size(), frames.size());
    set_model(fm);
  }
  ~Fixture() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
  void set_model(const tools::FloatModel& m) {
    const auto bytes = tools::encode_float_model(m);
    model.bytes = tools::to_aligned(bytes);
    auto r = format::decode(model.bytes.span(), p, format::ModelKind::float32);
    ASSERT_TRUE(r.has_value()) << r.error().what();
    model.view = *r;
  }
  quantize::CalibrationResult calibrate() {
    quantize::CalibrationOptions opt;
    opt.input_stats_frames = kStatsFrames;
    opt.max_stats_depth = kStatsMaxDepth;
    quantize::CalibrationResult cal;
    std::string err;
    EXPECT_TRUE(quantize::calibrate(model, frames, rows, opt, cal, err)) << err;
    return cal;
  }
  std::vector<Outputs> run_float() {
    tools::AlignedBytes arena(FloatEngine::arena_bytes(p));
    FloatEngine fe;
    EXPECT_TRUE(fe.prepare(model.view, arena.span()).has_value());
    std::vector<Outputs> outs;
    tools::Image img;
    std::string err;
    for (std::size_t r : rows) {
      EXPECT_TRUE(frames.load(r, img, err)) << err;
      Outputs o{};
      EXPECT_TRUE(fe.run(img.view(), o).has_value());
      outs.push_back(o);
    }
    return outs;
  }
};

double rel_diff(double a, double b) { return std::fabs(a - b) / std::max({std::fabs(a), std::fabs(b), 1e-6}); }

TEST(NnQuantize, EqualisationKeepsTheFloatOutputsAndRescalesTheStatistics) {
  Fixture f(5);
  const quantize::CalibrationResult cal = f.calibrate();
  const std::vector<Outputs> before = f.run_float();
  const quantize::EqualizationScales a = quantize::equalization_scales(cal, kEqualizeMax);
  int scaled = 0;
  for (const auto& tower : a)
    for (const auto& layer : tower)
      for (double v : layer) {
        EXPECT_GE(v, 1.0);
        EXPECT_LE(v, kEqualizeMax);
        scaled += v > 1.01 ? 1 : 0;
      }
  ASSERT_GT(scaled, 10) << "random model: no channel narrower than its tensor, nothing tested";

  tools::FloatModel eq = f.fm;
  quantize::CalibrationResult cal_eq = cal;
  quantize::apply_equalization(a, eq, cal_eq);
  f.set_model(eq);
  const std::vector<Outputs> after = f.run_float();
  for (std::size_t i = 0; i < before.size(); ++i)
    for (std::size_t k = 0; k < kOutputCount; ++k)
      EXPECT_LE(std::fabs(after[i][k] - before[i][k]), kFloatTol * std::max(1.0f, std::fabs(before[i][k])))
          << kOutputNames[k] << " frame " << i;

  // A fresh calibration of the equalised model sees what apply_equalization predicted.
  const quantize::CalibrationResult fresh = f.calibrate();
  for (std::size_t t = 0; t < kTowerCount; ++t) {
    for (std::size_t l = 0; l + 1 < kLayersPerTower; ++l) {
      const std::string where = std::string(kTowerPrefix[t]) + "." + std::string(kLayerNames[l]);
      EXPECT_LE(rel_diff(fresh.ranges.layer[t][l].max, cal_eq.ranges.layer[t][l].max), kFloatTol) << where;
      // Equalised: the tensor's range is unchanged and every live channel spans it (or got the
      // largest factor allowed).
      EXPECT_LE(rel_diff(fresh.ranges.layer[t][l].max, cal.ranges.layer[t][l].max), kFloatTol) << where;
      for (std::size_t c = 0; c < fresh.channel_max[t][l].size(); ++c) {
        EXPECT_LE(std::fabs(fresh.channel_max[t][l][c] - cal_eq.channel_max[t][l][c]), kFloatTol * cal.ranges.layer[t][l].max)
            << where << " channel " << c;
        if (a[t][l][c] < kEqualizeMax && cal.channel_max[t][l][c] > 0.0f) {
          EXPECT_LE(rel_diff(fresh.channel_max[t][l][c], cal.ranges.layer[t][l].max), kFloatTol) << where << " channel " << c;
        }
      }
      for (std::size_t i = 0; i < fresh.out_mean[t][l].size(); i += 7)
        EXPECT_LE(std::fabs(fresh.out_mean[t][l][i] - cal_eq.out_mean[t][l][i]),
                  kFloatTol * std::max(1.0, static_cast<double>(cal_eq.ranges.layer[t][l].max)))
            << where << " mean " << i;
    }
    for (std::size_t l = 0; l < kLayersPerTower; ++l) {
      const quantize::InputStats& s1 = fresh.input_stats[t][l];
      const quantize::InputStats& s2 = cal_eq.input_stats[t][l];
      ASSERT_EQ(s1.count, s2.count);
      if (s1.count == 0) continue;
      double top = 0.0;
      for (double v : s2.sum_outer) top = std::max(top, std::fabs(v));
      double top_sum = 0.0;
      for (double v : s2.sum) top_sum = std::max(top_sum, std::fabs(v));
      for (std::size_t i = 0; i < s1.sum.size(); ++i)
        EXPECT_LE(std::fabs(s1.sum[i] - s2.sum[i]), kFloatTol * top_sum) << kLayerNames[l] << " sum " << i;
      for (std::size_t i = 0; i < s1.sum_outer.size(); i += 13)
        EXPECT_LE(std::fabs(s1.sum_outer[i] - s2.sum_outer[i]), kFloatTol * top) << kLayerNames[l] << " outer " << i;
    }
  }
}

// sum over output channels of dw^T C dw: the output error variance weight rounding adds on the
// calibration inputs (C: their centred covariance), in units of the layer's output squared.
double rounding_error(const quantize::InputStats& st, const std::vector<float>& w, const tools::Int8Model& q,
                      std::size_t t, std::size_t l, int cout) {
  const auto d = static_cast<std::size_t>(st.depth);
  const double n = static_cast<double>(st.count);
  double e = 0.0;
  std::vector<double> dw(d);
  for (std::size_t c = 0; c < static_cast<std::size_t>(cout); ++c) {
    for (std::size_t k = 0; k < d; ++k)
      dw[k] = static_cast<double>(q.weight_scale[t][l][c]) * q.weight[t][l][c * d + k] - static_cast<double>(w[c * d + k]);
    double mean_err = 0.0;
    for (std::size_t k = 0; k < d; ++k) mean_err += dw[k] * st.sum[k] / n;
    double sq = 0.0;
    for (std::size_t i = 0; i < d; ++i)
      for (std::size_t j = 0; j < d; ++j) sq += dw[i] * dw[j] * st.sum_outer[i * d + j] / n;
    e += sq - mean_err * mean_err;
  }
  return e;
}

TEST(NnQuantize, GptqKeepsScalesAndLowersEveryLayersRoundingError) {
  Fixture f(7);
  const quantize::CalibrationResult cal = f.calibrate();
  quantize::QuantizeOptions opt;
  tools::Int8Model nearest, gptq;
  std::string err;
  opt.rounding = quantize::WeightRounding::nearest;
  ASSERT_TRUE(quantize::quantize_int8(f.fm, cal, opt, nearest, err)) << err;
  opt.rounding = quantize::WeightRounding::gptq;
  ASSERT_TRUE(quantize::quantize_int8(f.fm, cal, opt, gptq, err)) << err;
  int compared = 0;
  for (std::size_t t = 0; t < kTowerCount; ++t) {
    for (std::size_t l = 0; l < kLayersPerTower; ++l) {
      const std::string where = std::string(kTowerPrefix[t]) + "." + std::string(kLayerNames[l]);
      EXPECT_EQ(gptq.weight_scale[t][l], nearest.weight_scale[t][l]) << where;
      for (int8_t v : gptq.weight[t][l]) ASSERT_GE(v, -127) << where;
      const quantize::InputStats& st = cal.input_stats[t][l];
      const LayerSpec s = layer_spec(f.p, static_cast<int>(t), static_cast<int>(l));
      if (st.count == 0) {
        EXPECT_GT(s.depth, kStatsMaxDepth) << where << ": no statistics";
        EXPECT_EQ(gptq.weight[t][l], nearest.weight[t][l]) << where << ": without statistics GPTQ is nearest";
        continue;
      }
      const double en = rounding_error(st, f.fm.weight[t][l], nearest, t, l, s.out_channels);
      const double eg = rounding_error(st, f.fm.weight[t][l], gptq, t, l, s.out_channels);
      EXPECT_LT(eg, en) << where;
      ++compared;
    }
  }
  EXPECT_EQ(compared, 2 * (kLayersPerTower - 1));  // every layer but fc1, in both towers
}

TEST(NnQuantize, EqualisationRefusesPercentileRanges) {
  Fixture f(9);
  quantize::CalibrationOptions copt;
  copt.percentile = 99.9;
  quantize::CalibrationResult cal;
  std::string err;
  ASSERT_TRUE(quantize::calibrate(f.model, f.frames, f.rows, copt, cal, err)) << err;
  quantize::QuantizeOptions opt;
  opt.equalize_max = kEqualizeMax;
  tools::Int8Model q;
  EXPECT_FALSE(quantize::quantize_int8(f.fm, cal, opt, q, err));
  EXPECT_NE(err.find("percentile"), std::string::npos) << err;
}

}  // namespace
}  // namespace canopy::nn
