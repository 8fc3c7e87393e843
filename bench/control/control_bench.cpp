// Google Benchmark: one full control step (fusion + attitude + rate + mixer), float and Fixed.
// Prints the Fixed/float ratio of CPU time per step, measured in the same run, as the last line
// (CPU time rather than wall time: the shared build machines are heavily loaded).
#include <benchmark/benchmark.h>

#include <cstdio>
#include <map>
#include <string>

#include "bench/control/control_step.hpp"

namespace cb = canopy::bench;

namespace {

template <class T>
void BM_ControlStep(benchmark::State& state) {
  static const cb::Inputs<T> in = cb::make_inputs<T>();
  cb::Chain<T> chain;
  int i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(chain.step(in, i));
    i = (i + 1) & (cb::kSamples - 1);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_ControlStep<float>)->Name("ControlStep/float");
BENCHMARK(BM_ControlStep<canopy::math::Fixed>)->Name("ControlStep/fixed");

// Console output plus a record of each run's time per iteration.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  RatioReporter() : ConsoleReporter(OO_Tabular) {}
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const auto& r : runs) {
      if (r.run_type == Run::RT_Iteration || r.aggregate_name == "median") {
        ns_[r.run_name.function_name] = r.GetAdjustedCPUTime();
      }
    }
    ConsoleReporter::ReportRuns(runs);
  }
  double get(const std::string& n) const {
    auto it = ns_.find(n);
    return it == ns_.end() ? 0.0 : it->second;
  }

 private:
  std::map<std::string, double> ns_;
};

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  RatioReporter rep;
  benchmark::RunSpecifiedBenchmarks(&rep);
  const double f = rep.get("ControlStep/float"), x = rep.get("ControlStep/fixed");
  if (f > 0.0 && x > 0.0) {
    std::printf("control step (CPU time): float %.1f ns, fixed %.1f ns, fixed/float ratio %.2f (same run)\n", f, x,
                x / f);
  }
  benchmark::Shutdown();
  return 0;
}
