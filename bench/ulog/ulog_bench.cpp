// Logger cost per 1 kHz control tick (Google Benchmark, CPU time): the synthetic flight's
// publish step alone, then the same step + Logger::tick + a drain every 20 ticks. The
// difference is the logger's cost; bytes/s is what reaches the sink per simulated second.
#include <benchmark/benchmark.h>

#include <cstdio>

#include "bench/ulog/ulog_rig.hpp"

namespace {

double g_step_ns = 0, g_log_ns = 0, g_bytes_per_s = 0;

void BM_SynthStep(benchmark::State& state) {
  canopy::bench::LoggerRig rig;
  for (auto _ : state) {
    rig.step_only();
    benchmark::DoNotOptimize(rig.flight);
  }
}
BENCHMARK(BM_SynthStep);

void BM_SynthStepAndLog(benchmark::State& state) {
  canopy::bench::LoggerRig rig;
  for (auto _ : state) {
    rig.step_and_log();
    benchmark::DoNotOptimize(rig.flight);
  }
  const double seconds = static_cast<double>(rig.tick) / 1000.0;
  state.counters["bytes_per_s"] = static_cast<double>(rig.sink.bytes - rig.start_bytes) / seconds;
  state.counters["dropped"] = rig.logger.stats().dropped_messages;
  g_bytes_per_s = state.counters["bytes_per_s"];
}
BENCHMARK(BM_SynthStepAndLog);

class Collect : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      const double ns = r.GetAdjustedCPUTime();
      if (r.benchmark_name() == "BM_SynthStep") g_step_ns = ns;
      if (r.benchmark_name() == "BM_SynthStepAndLog") g_log_ns = ns;
    }
    ConsoleReporter::ReportRuns(runs);
  }
};

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  Collect reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  std::printf("logger per 1 kHz tick (CPU time): %.0f ns (step+log %.0f ns - step %.0f ns, same run); "
              "%.0f bytes/s at the default profile\n",
              g_log_ns - g_step_ns, g_log_ns, g_step_ns, g_bytes_per_s);
  return 0;
}
