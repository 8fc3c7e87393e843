// mtrl-compare: int8 model vs its float model on dataset frames (held-out frames, normally).
//   mtrl-compare --float float.mtrl --int8 int8.mtrl --data DIR [--frames N] [--json]
//                [--per-frame FILE.csv]
// Prints, per output, the float output range, max and mean |int8 - float|, the max error as
// a percentage of the float range and, when the frames are labelled, both models' MAE.
#include <cstdio>
#include <cstdlib>
#include <string>

#include "canopy_version.hpp"
#include "nn/quantize/quantize.hpp"

namespace {

constexpr const char* kUsage =
    "usage: mtrl-compare --float float.mtrl --int8 int8.mtrl --data DIR [--frames N] [--json]\n"
    "                    [--per-frame FILE.csv]\n"
    "  --per-frame: one CSV line per frame (both models' outputs, errors in % of range)\n";

int usage(const char* msg) {
  if (msg) std::fprintf(stderr, "mtrl-compare: %s\n", msg);
  std::fputs(kUsage, stderr);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "mtrl-compare", kUsage); rc >= 0) return rc;
  using namespace canopy::nn;
  std::string fpath, qpath, data, per_frame;
  long frames = 0;
  bool as_json = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "mtrl-compare: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--float") {
      fpath = next();
    } else if (a == "--int8") {
      qpath = next();
    } else if (a == "--data") {
      data = next();
    } else if (a == "--frames") {
      const char* v = next();
      char* end = nullptr;
      frames = std::strtol(v, &end, 10);
      if (end == v || *end != '\0' || frames <= 0) {
        std::fprintf(stderr, "mtrl-compare: --frames '%s' is not a positive integer\n", v);
        return 2;
      }
    } else if (a == "--per-frame") {
      per_frame = next();
    } else if (a == "--json") {
      as_json = true;
    } else {
      std::fprintf(stderr, "mtrl-compare: unknown argument '%s'\n", a.c_str());
      return usage(nullptr);
    }
  }
  if (fpath.empty() || qpath.empty() || data.empty()) return usage("--float, --int8 and --data are required");
  std::string err;
  quantize::LoadedModel fm, qm;
  if (!quantize::load_model(fpath, format::ModelKind::float32, fm, err) ||
      !quantize::load_model(qpath, format::ModelKind::int8, qm, err)) {
    std::fprintf(stderr, "mtrl-compare: %s\n", err.c_str());
    return 1;
  }
  quantize::FrameSource src;
  if (!src.open(data, fm.view.preset->input_h, fm.view.preset->input_w, err)) {
    std::fprintf(stderr, "mtrl-compare: %s\n", err.c_str());
    return 1;
  }
  if (frames > 0 && static_cast<std::size_t>(frames) > src.size()) {
    std::fprintf(stderr, "mtrl-compare: --frames %ld but %s holds %zu frames\n", frames, data.c_str(), src.size());
    return 1;
  }
  const auto rows = quantize::spread_rows(src.size(), frames > 0 ? static_cast<std::size_t>(frames) : src.size());
  quantize::CompareResult r;
  if (!quantize::compare(fm, qm, src, rows, r, err)) {
    std::fprintf(stderr, "mtrl-compare: %s\n", err.c_str());
    return 1;
  }
  if (!per_frame.empty()) {
    const std::string csv = quantize::compare_per_frame_csv(r, src);
    if (!tools::write_file(per_frame, std::as_bytes(std::span(csv.data(), csv.size())), err)) {
      std::fprintf(stderr, "mtrl-compare: %s\n", err.c_str());
      return 1;
    }
  }
  std::fputs(as_json ? quantize::compare_json(r).c_str() : quantize::compare_table(r).c_str(), stdout);
  return 0;
}
