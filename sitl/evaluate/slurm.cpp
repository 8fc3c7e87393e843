// sitl/evaluate: the Slurm backend (submit, one task, merge) — being written.
#include <cstdio>

#include "sitl/evaluate/evaluate_internal.hpp"

namespace canopy::sitl::evaluate::detail {
namespace {
int not_yet() {
  std::fprintf(stderr, "canopy-evaluate: error: --backend slurm, --task and --merge are not implemented yet; use --backend local\n");
  return 2;
}
}  // namespace
int run_slurm(const EvalOptions&) { return not_yet(); }
int run_task(const std::string&, const std::string&) { return not_yet(); }
int run_merge(const std::string&) { return not_yet(); }
}  // namespace canopy::sitl::evaluate::detail
