// mtrl-random-model: writes a deterministic random float32 or int8 model for a preset (to try
// the tools and benchmarks without a trained model; the weights mean nothing).
//   mtrl-random-model --preset paper|f405 --kind float|int8 [--seed N] --out FILE
#include <cstdio>
#include <cstdlib>
#include <string>

#include "canopy_version.hpp"
#include "nn/tools/tools.hpp"

using namespace canopy::nn;

namespace {
constexpr const char* kUsage = "usage: mtrl-random-model --preset paper|f405 --kind float|int8 [--seed N] --out FILE\n";
int usage(const std::string& msg) {
  std::fprintf(stderr, "mtrl-random-model: %s\n%s", msg.c_str(), kUsage);
  return 2;
}
}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "mtrl-random-model", kUsage); rc >= 0) return rc;
  const Preset* preset = nullptr;
  std::string kind;
  std::string out;
  unsigned long seed = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc) return usage(a + " needs a value");
    const std::string v = argv[++i];
    if (a == "--preset") {
      preset = find_preset(std::string_view(v));
      if (preset == nullptr) return usage("unknown preset '" + v + "' (paper, f405)");
    } else if (a == "--kind") {
      kind = v;
    } else if (a == "--seed") {
      char* end = nullptr;
      seed = std::strtoul(v.c_str(), &end, 10);
      if (end == v.c_str() || *end != '\0') return usage("--seed '" + v + "' is not a number");
    } else if (a == "--out") {
      out = v;
    } else {
      return usage("unknown argument '" + a + "'");
    }
  }
  if (preset == nullptr || out.empty()) return usage("--preset and --out are required");
  if (kind != "float" && kind != "int8") return usage("--kind must be float or int8");
  const auto s = static_cast<uint32_t>(seed);
  const std::vector<std::byte> bytes = kind == "float"
                                           ? tools::encode_float_model(tools::random_float_model(*preset, s))
                                           : tools::encode_int8_model(tools::random_int8_model(*preset, s));
  std::string err;
  if (!tools::write_file(out, bytes, err)) {
    std::fprintf(stderr, "mtrl-random-model: %s\n", err.c_str());
    return 1;
  }
  std::printf("mtrl-random-model: %s %s model, seed %lu, %zu bytes -> %s\n",
              std::string(preset->name).c_str(), kind.c_str(), seed, bytes.size(), out.c_str());
  return 0;
}
