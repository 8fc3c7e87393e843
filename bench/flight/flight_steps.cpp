// flight_steps [N]: takes off in altitude hold on the host board's plant, then flies N more
// 1 ms steps (default 10000). Under callgrind, run it twice with different N: the difference
// divided by the difference in N is the instruction count of one step (take-off cancels out).
#include <cstdio>
#include <cstdlib>

#include "tests/unit/flight/rig.hpp"

int main(int argc, char** argv) {
  long n = 10000;
  if (argc > 1) {
    char* end = nullptr;
    n = std::strtol(argv[1], &end, 10);
    if (end == argv[1] || *end != '\0' || n < 0) {
      std::fprintf(stderr, "flight_steps: '%s' is not a step count\n", argv[1]);
      return 2;
    }
  }
  canopy::flight::test::Rig rig;
  if (!rig.init()) {
    std::fprintf(stderr, "flight_steps: FlightCore init failed\n");
    return 1;
  }
  rig.take_off_althold(2.0f);
  for (long i = 0; i < n; ++i) rig.step();
  std::printf("altitude %.3f m after %ld steps\n", static_cast<double>(rig.quad.altitude_m()), n);
  return 0;
}
