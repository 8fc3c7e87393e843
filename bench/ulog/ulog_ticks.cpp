// N ticks of the logger rig for callgrind: instructions per tick =
// (Ir of canopy_ulog_ticks_log - Ir of canopy_ulog_ticks_step) / N.
//   ulog_ticks step|log N
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "bench/ulog/ulog_rig.hpp"

extern "C" __attribute__((noinline)) void canopy_ulog_ticks_step(canopy::bench::LoggerRig& rig, long n) {
  for (long i = 0; i < n; ++i) rig.step_only();
}
extern "C" __attribute__((noinline)) void canopy_ulog_ticks_log(canopy::bench::LoggerRig& rig, long n) {
  for (long i = 0; i < n; ++i) rig.step_and_log();
}

int main(int argc, char** argv) {
  const long n = argc == 3 ? std::strtol(argv[2], nullptr, 10) : 0;
  if (argc != 3 || n <= 0 || (std::strcmp(argv[1], "step") != 0 && std::strcmp(argv[1], "log") != 0)) {
    std::fprintf(stderr, "usage: ulog_ticks step|log N\n");
    return 2;
  }
  canopy::bench::LoggerRig rig;
  if (std::strcmp(argv[1], "step") == 0) canopy_ulog_ticks_step(rig, n);
  else canopy_ulog_ticks_log(rig, n);
  std::printf("%ld ticks, %llu bytes logged\n", n, static_cast<unsigned long long>(rig.sink.bytes));
  return 0;
}
