// mtrl-quantize: float32 MTRL model + calibration frames -> int8 model (DESIGN §7).
//   mtrl-quantize --model float.mtrl --calib DIR --frames N [--percentile P] --out int8.mtrl
//                 [--ranges FILE.json] [--no-bias-correction] [--rounding nearest|gptq]
//                 [--stats-frames K] [--stats-max-depth D] [--equalize A] [--headroom H]
//                 [--write-float used.mtrl] [--quiet]
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <string>

#include "canopy_version.hpp"
#include "nn/quantize/quantize.hpp"

namespace {

using namespace canopy::nn;

constexpr double kProgressPeriodS = 2.0;
constexpr long kDefaultStatsFrames = 1000;
constexpr double kDefaultEqualize = 16.0;  // largest per-channel factor of range equalisation
// Room above every calibrated activation max (docs/nn.md: held-out frames go past the
// calibrated range of some equalised channels; 1.25 covered 2,000 of them).
constexpr double kDefaultHeadroom = 1.25;

constexpr const char* kUsage =
               "usage: mtrl-quantize --model float.mtrl --calib DIR --frames N [--percentile P]\n"
               "                     --out int8.mtrl [--ranges ranges.json] [--no-bias-correction]\n"
               "                     [--rounding nearest|gptq] [--stats-frames K]\n"
               "                     [--stats-max-depth D] [--equalize A]\n"
               "                     [--headroom H] [--write-float used.mtrl] [--quiet]\n"
               "  DIR: a dataset (docs/dataset.md) or a folder of .ppm frames; N frames are\n"
               "  taken evenly spread over it. P in [50, 100): clip each activation range to\n"
               "  the P-th percentile of its values (default: plain min/max). Biases are corrected for\n"
               "  the mean error of weight and input rounding unless --no-bias-correction.\n"
               "  --rounding gptq (default): weight levels chosen to minimise each layer's output\n"
               "  error over the input statistics of K of the calibration frames (default: all N,\n"
               "  at most 1000); nearest: every weight rounded to its nearest level. Layers with\n"
               "  more than D weights per output channel (--stats-max-depth D, default 4096) are\n"
               "  rounded to nearest. --equalize A: scale every ReLU channel up to its tensor's\n"
               "  range (at most A times) and fold 1/A into the next layer (same float function);\n"
               "  default 16 with min/max ranges, 0 (off) with --percentile; --no-equalize-last\n"
               "  leaves fc3 (the heads' input) unscaled.\n"
               "  --headroom H: every activation range's max times H (default 1.25 with min/max\n"
               "  ranges, 1 with --percentile). --write-float: the float\n"
               "  model actually quantised (equalised).\n";

int usage(const char* msg) {
  if (msg) std::fprintf(stderr, "mtrl-quantize: %s\n", msg);
  std::fputs(kUsage, stderr);
  return 2;
}

bool parse_positive(const char* s, long& v) {
  char* end = nullptr;
  v = std::strtol(s, &end, 10);
  return end != s && *end == '\0' && v > 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "mtrl-quantize", kUsage); rc >= 0) return rc;
  std::string model_path, calib, out_path, ranges_path;
  long frames = 0;
  double percentile = 0.0;
  bool quiet = false;
  bool bias_correction = true;
  quantize::WeightRounding rounding = quantize::WeightRounding::gptq;
  long stats_frames = 0;
  long stats_max_depth = 0;
  double equalize_max = -1.0;  // not given: kDefaultEqualize with min/max ranges, off with --percentile
  double headroom = -1.0;  // not given: kDefaultHeadroom with min/max ranges, 1 with --percentile
  std::string used_float_path;
  bool equalize_last = true;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&](const char* what) -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "mtrl-quantize: %s needs a value\n", what);
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--model") {
      model_path = next("--model");
    } else if (a == "--calib") {
      calib = next("--calib");
    } else if (a == "--frames") {
      const char* v = next("--frames");
      if (!parse_positive(v, frames)) {
        std::fprintf(stderr, "mtrl-quantize: --frames '%s' is not a positive integer\n", v);
        return 2;
      }
    } else if (a == "--percentile") {
      const char* v = next("--percentile");
      char* end = nullptr;
      percentile = std::strtod(v, &end);
      if (end == v || *end != '\0' || !(percentile >= 50.0 && percentile < 100.0)) {
        std::fprintf(stderr, "mtrl-quantize: --percentile '%s' must be a number in [50, 100)\n", v);
        return 2;
      }
    } else if (a == "--out") {
      out_path = next("--out");
    } else if (a == "--ranges") {
      ranges_path = next("--ranges");
    } else if (a == "--rounding") {
      const std::string v = next("--rounding");
      if (v == "gptq") {
        rounding = quantize::WeightRounding::gptq;
      } else if (v == "nearest") {
        rounding = quantize::WeightRounding::nearest;
      } else {
        std::fprintf(stderr, "mtrl-quantize: --rounding '%s' is not nearest or gptq\n", v.c_str());
        return 2;
      }
    } else if (a == "--stats-frames") {
      const char* v = next("--stats-frames");
      if (!parse_positive(v, stats_frames)) {
        std::fprintf(stderr, "mtrl-quantize: --stats-frames '%s' is not a positive integer\n", v);
        return 2;
      }
    } else if (a == "--stats-max-depth") {
      const char* v = next("--stats-max-depth");
      if (!parse_positive(v, stats_max_depth)) {
        std::fprintf(stderr, "mtrl-quantize: --stats-max-depth '%s' is not a positive integer\n", v);
        return 2;
      }
    } else if (a == "--equalize") {
      const char* v = next("--equalize");
      char* end = nullptr;
      equalize_max = std::strtod(v, &end);
      if (end == v || *end != '\0' || !(equalize_max == 0.0 || (equalize_max >= 1.0 && equalize_max <= 1e6))) {
        std::fprintf(stderr, "mtrl-quantize: --equalize '%s' must be 0 (off) or a number in [1, 1e6]\n", v);
        return 2;
      }
    } else if (a == "--headroom") {
      const char* v = next("--headroom");
      char* end = nullptr;
      headroom = std::strtod(v, &end);
      if (end == v || *end != '\0' || !(headroom >= 1.0 && headroom <= 16.0)) {
        std::fprintf(stderr, "mtrl-quantize: --headroom '%s' must be a number in [1, 16]\n", v);
        return 2;
      }
    } else if (a == "--write-float") {
      used_float_path = next("--write-float");
    } else if (a == "--no-equalize-last") {
      equalize_last = false;
    } else if (a == "--no-bias-correction") {
      bias_correction = false;
    } else if (a == "--quiet") {
      quiet = true;
    } else if (a == "-h" || a == "--help") {
      usage(nullptr);
      return 0;
    } else {
      std::fprintf(stderr, "mtrl-quantize: unknown argument '%s'\n", a.c_str());
      return usage(nullptr);
    }
  }
  if (model_path.empty() || calib.empty() || out_path.empty() || frames == 0)
    return usage("--model, --calib, --frames and --out are required");

  std::string err;
  quantize::LoadedModel fm;
  if (!quantize::load_model(model_path, format::ModelKind::float32, fm, err)) {
    std::fprintf(stderr, "mtrl-quantize: %s\n", err.c_str());
    return 1;
  }
  const Preset& p = *fm.view.preset;
  quantize::FrameSource src;
  if (!src.open(calib, p.input_h, p.input_w, err)) {
    std::fprintf(stderr, "mtrl-quantize: calibration set: %s\n", err.c_str());
    return 1;
  }
  if (static_cast<std::size_t>(frames) > src.size()) {
    std::fprintf(stderr, "mtrl-quantize: --frames %ld but %s holds %zu frames\n", frames,
                 calib.c_str(), src.size());
    return 1;
  }
  if (equalize_max > 0.0 && percentile != 0.0) {
    std::fprintf(stderr, "mtrl-quantize: --equalize needs min/max ranges; it cannot be used with --percentile\n");
    return 2;
  }
  if (equalize_max < 0.0) equalize_max = percentile != 0.0 ? 0.0 : kDefaultEqualize;
  if (headroom < 0.0) headroom = percentile != 0.0 ? 1.0 : kDefaultHeadroom;
  if (stats_frames > frames) {
    std::fprintf(stderr, "mtrl-quantize: --stats-frames %ld is more than --frames %ld\n", stats_frames, frames);
    return 1;
  }
  if (stats_frames > 0 && rounding != quantize::WeightRounding::gptq) {
    std::fprintf(stderr, "mtrl-quantize: --stats-frames needs --rounding gptq\n");
    return 2;
  }
  const auto rows = quantize::spread_rows(src.size(), static_cast<std::size_t>(frames));
  if (!quiet)
    std::printf("mtrl-quantize: preset %.*s, %zu calibration frames from %s, %s\n",
                static_cast<int>(p.name.size()), p.name.data(), rows.size(), calib.c_str(),
                percentile != 0.0 ? ("percentile " + std::to_string(percentile)).c_str() : "min/max");

  quantize::CalibrationOptions opt;
  opt.percentile = percentile;
  if (stats_max_depth > 0) opt.max_stats_depth = static_cast<int>(stats_max_depth);
  if (rounding == quantize::WeightRounding::gptq)
    opt.input_stats_frames = static_cast<std::size_t>(stats_frames > 0 ? stats_frames : std::min(frames, kDefaultStatsFrames));
  const auto t0 = std::chrono::steady_clock::now();
  auto last = t0;
  if (!quiet) {
    opt.progress = [&](std::size_t done, std::size_t total, int pass) {
      const auto now = std::chrono::steady_clock::now();
      if (done != total && std::chrono::duration<double>(now - last).count() < kProgressPeriodS) return;
      last = now;
      const int bar = static_cast<int>(25 * done / total);
      std::printf("calibrate pass %d/%d [%-25.*s] %zu/%zu frames\n", pass + 1, percentile != 0.0 ? 2 : 1, bar,
                  "#########################", done, total);
      std::fflush(stdout);
    };
  }
  quantize::CalibrationResult cal;
  if (!quantize::calibrate(fm, src, rows, opt, cal, err)) {
    std::fprintf(stderr, "mtrl-quantize: %s\n", err.c_str());
    return 1;
  }
  tools::Int8Model qm;
  quantize::QuantizeOptions qopt;
  qopt.bias_correction = bias_correction;
  qopt.rounding = rounding;
  qopt.equalize_max = equalize_max;
  qopt.headroom = headroom;
  qopt.equalize_last = equalize_last;
  quantize::QuantizeUsed used;
  if (!quantize::quantize_int8(quantize::float_model_from_view(fm.view), cal, qopt, qm, used, err)) {
    std::fprintf(stderr, "mtrl-quantize: %s\n", err.c_str());
    return 1;
  }
  if (!used_float_path.empty() && !tools::write_file(used_float_path, tools::encode_float_model(used.float_model), err)) {
    std::fprintf(stderr, "mtrl-quantize: %s\n", err.c_str());
    return 1;
  }
  const std::vector<std::byte> bytes = tools::encode_int8_model(qm);
  // The int8 engine must accept what we write: decode and prepare it before saving.
  tools::AlignedBytes check = tools::to_aligned(bytes);
  auto dec = format::decode(check.span(), p, format::ModelKind::int8);
  if (!dec) {
    std::fprintf(stderr, "mtrl-quantize: internal error, the int8 model does not decode: %s\n", dec.error().what());
    return 1;
  }
  {
    tools::AlignedBytes arena(Int8Engine::arena_bytes(p));
    Int8Engine eng;
    const format::ModelView view = dec.value();
    if (auto s = eng.prepare(view, arena.span()); !s) {
      std::fprintf(stderr, "mtrl-quantize: the int8 engine rejects the quantised model: %s\n", s.error().what());
      return 1;
    }
  }
  if (!tools::write_file(out_path, bytes, err)) {
    std::fprintf(stderr, "mtrl-quantize: %s\n", err.c_str());
    return 1;
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  nlohmann::json rj;
  rj["frames"] = cal.frames;
  rj["percentile"] = percentile;
  rj["bias_correction"] = bias_correction;
  rj["rounding"] = rounding == quantize::WeightRounding::gptq ? "gptq" : "nearest";
  rj["stats_frames"] = cal.input_stats_frame_count;
  rj["equalize"] = equalize_max;
  rj["headroom"] = headroom;
  rj["equalize_last"] = equalize_last;
  rj["input"] = {{"min", cal.ranges.input.min}, {"max", cal.ranges.input.max},
                 {"scale", qm.input_scale}, {"zero_point", qm.input_zp}};
  for (std::size_t t = 0; t < kTowerCount; ++t) {
    for (std::size_t l = 0; l + 1 < kLayersPerTower; ++l) {
      const std::string name = std::string(kTowerPrefix[t]) + "." + std::string(kLayerNames[l]) + ".out";
      rj["tensors"][name] = {{"observed_min", cal.observed_min_max.layer[t][l].min},
                             {"observed_max", cal.observed_min_max.layer[t][l].max},
                             {"calibrated_min", cal.ranges.layer[t][l].min},
                             {"calibrated_max", cal.ranges.layer[t][l].max},
                             {"min", used.ranges.layer[t][l].min},
                             {"max", used.ranges.layer[t][l].max},
                             {"scale", qm.out_scale[t][l]},
                             {"zero_point", qm.out_zp[t][l]}};
    }
  }
  if (!ranges_path.empty()) {
    const std::string text = rj.dump(2) + "\n";
    if (!tools::write_file(ranges_path, std::as_bytes(std::span(text.data(), text.size())), err)) {
      std::fprintf(stderr, "mtrl-quantize: %s\n", err.c_str());
      return 1;
    }
  }
  if (!quiet) {
    std::printf("%-16s %12s %12s %12s %5s\n", "tensor", "min", "max", "scale", "zp");
    std::printf("%-16s %12.5g %12.5g %12.5g %5d\n", "input", static_cast<double>(cal.ranges.input.min),
                static_cast<double>(cal.ranges.input.max), static_cast<double>(qm.input_scale), qm.input_zp);
    for (std::size_t t = 0; t < kTowerCount; ++t) {
      for (std::size_t l = 0; l + 1 < kLayersPerTower; ++l) {
        const std::string name = std::string(kTowerPrefix[t]) + "." + std::string(kLayerNames[l]) + ".out";
        std::printf("%-16s %12.5g %12.5g %12.5g %5d\n", name.c_str(),
                    static_cast<double>(used.ranges.layer[t][l].min), static_cast<double>(used.ranges.layer[t][l].max),
                    static_cast<double>(qm.out_scale[t][l]), qm.out_zp[t][l]);
      }
    }
    std::printf("wrote %s (%zu bytes) in %.1f s\n", out_path.c_str(), bytes.size(), secs);
  }
  return 0;
}
