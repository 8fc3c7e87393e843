// canopy-sim: the SITL simulator process (see sitl/sim/sim.hpp and docs/sitl.md).
#include <cstdio>

#include "canopy_version.hpp"
#include "sitl/sim/sim.hpp"

int main(int argc, char** argv) {
  if (const int rc = canopy::tool_info_flags(argc, argv, "canopy-sim", nullptr); rc >= 0) return rc;
  const canopy::sitl::SimParse p = canopy::sitl::parse_sim_options(argc, argv);
  if (!p.ok) {
    std::fprintf(stderr, "canopy-sim: error: %s\n%s", p.error.c_str(), canopy::sitl::sim_usage());
    return 2;
  }
  if (p.options.help) {
    std::fputs(canopy::sitl::sim_usage(), stdout);
    return 0;
  }
  return canopy::sitl::run_simulator(p.options);
}
