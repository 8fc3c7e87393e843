// mtrl-constant-model: writes a valid int8 model whose outputs are constants, whatever the
// frame: every weight is zero and the heads' int32 biases carry the values. The "fly forward"
// baseline of the evaluation (docs/training.md) is such a model, run by the same engine.
//   mtrl-constant-model --preset paper|f405 --out FILE [--values x,y,z,qw,qx,qy,qz]
// Default values: 0.05 m forward per frame in the heading frame (1 m/s at 20 fps), level, no turn.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "canopy_version.hpp"
#include "nn/tools/tools.hpp"

using namespace canopy::nn;

namespace {
// Head weight scale: a power of two, so a value v is stored as round(v * 2^20) (resolution
// about 1e-6) with the hidden layers' output scale 1; |v| must stay within kMaxAbsValue so
// the bias fits int32 with room to spare.
constexpr float kHeadWeightScale = 1.0f / 1048576.0f;  // 2^-20
constexpr double kMaxAbsValue = 1000.0;
constexpr float kHiddenWeightScale = 1.0f / 127.0f;    // any positive scale: weights are 0
constexpr int32_t kReluZeroPoint = -128;               // real 0 at the bottom of the int8 range
constexpr double kQuatNormTolerance = 1e-3;            // as docs/dataset.md's labels
constexpr std::array<float, kOutputCount> kForward = {0.05f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f};

constexpr const char* kUsage =
    "usage: mtrl-constant-model --preset paper|f405 --out FILE [--values x,y,z,qw,qx,qy,qz]   (default 0.05,0,0,1,0,0,0)\n";
int usage(const std::string& msg) {
  std::fprintf(stderr, "mtrl-constant-model: %s\n%s", msg.c_str(), kUsage);
  return 2;
}

bool parse_values(const std::string& text, std::array<float, kOutputCount>& out, std::string& err) {
  std::size_t at = 0;
  for (int k = 0; k < kOutputCount; ++k) {
    const std::size_t comma = text.find(',', at);
    const bool last = k == kOutputCount - 1;
    if (!last && comma == std::string::npos) {
      err = "--values has " + std::to_string(k + 1) + " value(s), needs 7 (x,y,z,qw,qx,qy,qz)";
      return false;
    }
    const std::string item = text.substr(at, last ? std::string::npos : comma - at);
    const std::string name(kOutputNames[static_cast<std::size_t>(k)]);
    if (last && item.find(',') != std::string::npos) {
      err = "--values has more than 7 values";
      return false;
    }
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (item.empty() || end == item.c_str() || *end != '\0') {
      err = "--values: " + name + " is '" + item + "', not a number";
      return false;
    }
    if (!std::isfinite(v) || std::fabs(v) > kMaxAbsValue) {
      err = "--values: " + name + " is " + item + ", outside +-1000 or not finite";
      return false;
    }
    out[static_cast<std::size_t>(k)] = static_cast<float>(v);
    at = comma + 1;
  }
  const double n = std::sqrt(double(out[3]) * out[3] + double(out[4]) * out[4] + double(out[5]) * out[5] +
                             double(out[6]) * out[6]);
  if (std::fabs(n - 1.0) > kQuatNormTolerance) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "--values: quaternion (qw,qx,qy,qz) has norm %.6f, expected 1 +- 0.001", n);
    err = buf;
    return false;
  }
  return true;
}

tools::Int8Model constant_model(const Preset& p, const std::array<float, kOutputCount>& values) {
  tools::Int8Model m;
  m.preset = &p;
  m.input_scale = 1.0f;
  m.input_zp = -100;  // as mtrl-quantize: pixel - mean over the full 0..255 range
  int first_output = 0;
  for (int t = 0; t < kTowerCount; ++t) {
    const auto ts = static_cast<std::size_t>(t);
    for (int l = 0; l < kLayersPerTower; ++l) {
      const LayerSpec s = layer_spec(p, t, l);
      const auto ls = static_cast<std::size_t>(l);
      const bool head = s.kind == LayerKind::head;
      m.weight[ts][ls].assign(static_cast<std::size_t>(s.weight_count()), int8_t{0});
      m.bias[ts][ls].assign(static_cast<std::size_t>(s.bias_count()), int32_t{0});
      m.weight_scale[ts][ls].assign(static_cast<std::size_t>(s.out_channels),
                                    head ? kHeadWeightScale : kHiddenWeightScale);
      if (head) {
        for (int c = 0; c < s.out_channels; ++c) {
          const double v = values[static_cast<std::size_t>(first_output + c)];
          m.bias[ts][ls][static_cast<std::size_t>(c)] =
              static_cast<int32_t>(std::lround(v / (1.0 * double(kHeadWeightScale))));
        }
        first_output += s.out_channels;
      } else {
        m.out_scale[ts][ls] = 1.0f;
        m.out_zp[ts][ls] = kReluZeroPoint;
      }
    }
  }
  return m;
}
}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "mtrl-constant-model", kUsage); rc >= 0) return rc;
  const Preset* preset = nullptr;
  std::string out;
  std::array<float, kOutputCount> values = kForward;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc) return usage(a + " needs a value");
    const std::string v = argv[++i];
    if (a == "--preset") {
      preset = find_preset(std::string_view(v));
      if (preset == nullptr) return usage("unknown preset '" + v + "' (paper, f405)");
    } else if (a == "--out") {
      out = v;
    } else if (a == "--values") {
      std::string err;
      if (!parse_values(v, values, err)) return usage(err);
    } else {
      return usage("unknown argument '" + a + "'");
    }
  }
  if (preset == nullptr || out.empty()) return usage("--preset and --out are required");
  const std::vector<std::byte> bytes = tools::encode_int8_model(constant_model(*preset, values));

  // The written file must decode, prepare and give the values on a frame (mid-grey).
  tools::AlignedBytes file = tools::to_aligned(bytes);
  auto view = format::decode(file.span(), *preset);
  if (!view) {
    std::fprintf(stderr, "mtrl-constant-model: internal: model does not decode: %s\n", view.error().what());
    return 1;
  }
  tools::AlignedBytes arena(Int8Engine::arena_bytes(*preset));
  Int8Engine engine;
  auto st = engine.prepare(*view, arena.span());
  tools::Image grey;
  grey.h = preset->input_h;
  grey.w = preset->input_w;
  grey.bgr.assign(static_cast<std::size_t>(grey.h) * static_cast<std::size_t>(grey.w) * 3u, uint8_t{128});
  Outputs y{};
  if (st) st = engine.run(grey.view(), y);
  if (!st) {
    std::fprintf(stderr, "mtrl-constant-model: internal: engine refused the model: %s\n", st.error().what());
    return 1;
  }
  for (int k = 0; k < kOutputCount; ++k) {
    const auto ks = static_cast<std::size_t>(k);
    if (std::fabs(y[ks] - values[ks]) > kHeadWeightScale) {
      std::fprintf(stderr, "mtrl-constant-model: internal: output %s is %g, wanted %g\n",
                   std::string(kOutputNames[ks]).c_str(), double(y[ks]), double(values[ks]));
      return 1;
    }
  }
  std::string err;
  if (!tools::write_file(out, bytes, err)) {
    std::fprintf(stderr, "mtrl-constant-model: %s\n", err.c_str());
    return 1;
  }
  std::printf("mtrl-constant-model: %s int8 model, constant outputs", std::string(preset->name).c_str());
  for (int k = 0; k < kOutputCount; ++k)
    std::printf(" %s %g", std::string(kOutputNames[static_cast<std::size_t>(k)]).c_str(),
                double(values[static_cast<std::size_t>(k)]));
  std::printf(", %zu bytes -> %s\n", bytes.size(), out.c_str());
  return 0;
}
