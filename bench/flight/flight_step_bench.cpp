// Google Benchmark: one 1 ms step of the whole FlightCore (every task due in it: the gyro chain,
// and at their rates rx, attitude, position, telemetry, cli, network) hovering in altitude hold
// on the host board's plant, which is stepped too (its cost is the same for any core).
// CPU time, not wall time: the shared build machines are loaded.
#include <benchmark/benchmark.h>

#include "tests/unit/flight/rig.hpp"

namespace {
using canopy::flight::test::Rig;

void BM_FlightCoreStep(benchmark::State& state) {
  Rig rig;
  if (!rig.init()) {
    state.SkipWithError("FlightCore init failed");
    return;
  }
  rig.take_off_althold(2.0f);
  for (auto _ : state) rig.step();
  state.SetItemsProcessed(state.iterations());
  state.counters["altitude_m"] = rig.quad.altitude_m();
}
BENCHMARK(BM_FlightCoreStep)->Name("FlightCoreStep/althold")->MinTime(1.0);

}  // namespace

BENCHMARK_MAIN();
