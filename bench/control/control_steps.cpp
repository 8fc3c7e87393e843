// Runs N control steps of one scalar type for instruction counting with callgrind:
//   valgrind --tool=callgrind --toggle-collect=canopy_control_steps_float
//       build/sitl/bench/control/control_steps float 10000
// Instructions per step = Ir reported for the toggled function / N.
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "bench/control/control_step.hpp"

namespace cb = canopy::bench;

namespace {
volatile float g_sink = 0.0f;  // keeps the results observable
}

extern "C" __attribute__((noinline)) void canopy_control_steps_float(const cb::Inputs<float>& in,
                                                                      cb::Chain<float>& c, int n) {
  float acc = 0.0f;
  for (int i = 0; i < n; ++i) acc += c.step(in, i & (cb::kSamples - 1));
  g_sink = acc;
}

extern "C" __attribute__((noinline)) void canopy_control_steps_fixed(
    const cb::Inputs<canopy::math::Fixed>& in, cb::Chain<canopy::math::Fixed>& c, int n) {
  canopy::math::Fixed acc{};
  for (int i = 0; i < n; ++i) acc += c.step(in, i & (cb::kSamples - 1));
  g_sink = static_cast<float>(acc);
}

int main(int argc, char** argv) {
  if (argc != 3 || (std::strcmp(argv[1], "float") != 0 && std::strcmp(argv[1], "fixed") != 0)) {
    std::fprintf(stderr, "usage: %s float|fixed N\n", argv[0]);
    return 2;
  }
  char* end = nullptr;
  const long n = std::strtol(argv[2], &end, 10);
  if (end == argv[2] || *end != '\0' || n <= 0 || n > 100000000) {
    std::fprintf(stderr, "error: N must be an integer in 1..100000000, got '%s'\n", argv[2]);
    return 2;
  }
  static cb::Inputs<float> in_f = cb::make_inputs<float>();
  static cb::Inputs<canopy::math::Fixed> in_x = cb::make_inputs<canopy::math::Fixed>();
  if (argv[1][1] == 'l') {
    static cb::Chain<float> c;
    canopy_control_steps_float(in_f, c, static_cast<int>(n));
  } else {
    static cb::Chain<canopy::math::Fixed> c;
    canopy_control_steps_fixed(in_x, c, static_cast<int>(n));
  }
  std::printf("%s: %ld control steps done\n", argv[1], n);
  return 0;
}
