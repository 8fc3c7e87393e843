// Host / SITL implementation of the assert hook. Board builds provide their own
// (boards/<board>/), which records the location and resets through the watchdog.
#include "firmware/base/base.hpp"

#if !defined(CANOPY_BOARD_PROVIDES_ASSERT)
#include <cstdio>
#include <cstdlib>

namespace canopy {
[[noreturn]] void assert_failed(const char* file, int line, const char* expr) {
  std::fprintf(stderr, "canopy: assertion failed at %s:%d: %s\n", file, line, expr);
  std::abort();
}
}  // namespace canopy
#endif
