// mtrl-embed: model file -> C++ header with an aligned constexpr byte array (board builds).
//   mtrl-embed --model M --out HEADER [--name Name]
#include <cstdio>
#include <string>

#include "canopy_version.hpp"
#include "nn/tools/tools.hpp"

using namespace canopy::nn;

namespace {
constexpr const char* kUsage = "usage: mtrl-embed --model FILE --out HEADER.hpp [--name Name]\n";
int usage(const std::string& msg) {
  std::fprintf(stderr, "mtrl-embed: %s\n%s", msg.c_str(), kUsage);
  return 2;
}
bool valid_identifier(const std::string& s) {
  if (s.empty() || (s[0] >= '0' && s[0] <= '9')) return false;
  for (char c : s) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
    if (!ok) return false;
  }
  return true;
}
}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "mtrl-embed", kUsage); rc >= 0) return rc;
  std::string model;
  std::string out;
  std::string name = "Model";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](std::string& dst) {
      if (i + 1 >= argc) return false;
      dst = argv[++i];
      return true;
    };
    if (a == "--model") {
      if (!value(model)) return usage("--model needs a file");
    } else if (a == "--out") {
      if (!value(out)) return usage("--out needs a file");
    } else if (a == "--name") {
      if (!value(name)) return usage("--name needs an identifier");
    } else {
      return usage("unknown argument '" + a + "'");
    }
  }
  if (model.empty() || out.empty()) return usage("--model and --out are required");
  if (!valid_identifier(name)) return usage("--name '" + name + "' is not a C++ identifier");
  tools::AlignedBytes bytes;
  std::string err;
  if (!tools::read_file(model, bytes, err)) {
    std::fprintf(stderr, "mtrl-embed: %s\n", err.c_str());
    return 1;
  }
  auto preset = format::peek_preset(bytes.span());
  if (!preset) {
    std::fprintf(stderr, "mtrl-embed: '%s': %s\n", model.c_str(), preset.error().what());
    return 1;
  }
  auto view = format::decode(bytes.span(), **preset);
  if (!view) {
    std::fprintf(stderr, "mtrl-embed: '%s': %s\n", model.c_str(), view.error().what());
    return 1;
  }
  std::string base = model;
  if (const auto slash = base.find_last_of('/'); slash != std::string::npos) base = base.substr(slash + 1);
  const std::string text = tools::embed_header(bytes.span(), name, base);
  if (!tools::write_file(out, std::as_bytes(std::span(text.data(), text.size())), err)) {
    std::fprintf(stderr, "mtrl-embed: %s\n", err.c_str());
    return 1;
  }
  std::printf("mtrl-embed: %s (%s, %zu bytes, CRC-32 0x%08x) -> %s as canopy::nn::embedded::k%s\n",
              model.c_str(), std::string((*preset)->name).c_str(), bytes.size(),
              static_cast<unsigned>(tools::model_crc(bytes.span())), out.c_str(), name.c_str());
  return 0;
}
