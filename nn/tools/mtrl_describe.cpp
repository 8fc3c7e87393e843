// mtrl-describe: prints the MTRL topology of a preset (or all) as JSON or Markdown.
//   mtrl-describe [--preset paper|f405] [--json | --markdown]
#include <cstdio>
#include <cstring>
#include <string>

#include "canopy_version.hpp"
#include "nn/tools/tools.hpp"

namespace {
constexpr const char* kUsage =
    "usage: mtrl-describe [--preset NAME] [--json | --markdown]\n"
    "presets: paper, f405 (default: all; --markdown always lists all)\n";
int usage(const char* msg) {
  std::fprintf(stderr, "mtrl-describe: %s\n%s", msg, kUsage);
  return 2;
}
}  // namespace

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "mtrl-describe", kUsage); rc >= 0) return rc;
  using namespace canopy::nn;
  const Preset* preset = nullptr;
  bool json = false;
  bool markdown = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--preset") {
      if (i + 1 >= argc) return usage("--preset needs a name");
      preset = find_preset(std::string_view(argv[++i]));
      if (preset == nullptr) {
        std::fprintf(stderr, "mtrl-describe: unknown preset '%s' (known: paper, f405)\n", argv[i]);
        return 2;
      }
    } else if (a == "--json") {
      json = true;
    } else if (a == "--markdown") {
      markdown = true;
    } else if (a == "-h" || a == "--help") {
      usage("help");
      return 0;
    } else {
      return usage(("unknown argument '" + a + "'").c_str());
    }
  }
  if (markdown) {
    std::fputs(tools::describe_markdown().c_str(), stdout);
    return 0;
  }
  (void)json;  // JSON is the default output; --json is accepted for explicit scripts
  const std::string s = preset ? tools::describe_json(*preset) + "\n" : tools::describe_all_json();
  std::fputs(s.c_str(), stdout);
  return 0;
}
