// canopy-evaluate: the paper's evaluation harness (sitl/evaluate; `canopy evaluate` runs it).
#include <cstdio>

#include "canopy_version.hpp"
#include "sitl/evaluate/evaluate.hpp"

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "canopy-evaluate", nullptr); rc >= 0) return rc;
  using namespace canopy::sitl::evaluate;
  const EvalParse p = parse_eval_options(argc, argv);
  if (!p.ok) {
    std::fprintf(stderr, "canopy-evaluate: error: %s\n%s", p.error.c_str(), eval_usage());
    return 2;
  }
  if (p.options.help) {
    std::fputs(eval_usage(), stdout);
    return 0;
  }
  return run_evaluation(p.options);
}
