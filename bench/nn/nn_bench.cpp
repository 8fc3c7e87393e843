// MTRL engine benchmarks (paper preset, one core): float reference vs optimised int8 latency,
// int8 MAC rate as a fraction of a register-only peak loop of the kernel's own instructions,
// model bytes. Ratios are computed from the runs of this one process and printed at the end.
// Run: build/<dir>/bench/nn/nn_bench  (docs/nn.md has the recorded numbers).
#include <benchmark/benchmark.h>

#include <cstdio>
#include <map>
#include <string>

#include "nn/engine/engine.hpp"
#include "nn/engine/optimised/optimised_ops.hpp"
#include "nn/tools/tools.hpp"

#if defined(__AVX2__)
#include <immintrin.h>
#endif

using namespace canopy::nn;

namespace {

constexpr uint32_t kSeed = 1;

struct Paper {
  std::vector<std::byte> float_bytes;
  std::vector<std::byte> int8_bytes;
  tools::AlignedBytes float_file;
  tools::AlignedBytes int8_file;
  format::ModelView float_view;
  format::ModelView int8_view;
  tools::Image image;
};

Paper& paper() {
  static Paper* p = [] {
    auto* s = new Paper;
    s->float_bytes = tools::encode_float_model(tools::random_float_model(kPresetPaper, kSeed));
    s->int8_bytes = tools::encode_int8_model(tools::random_int8_model(kPresetPaper, kSeed));
    s->float_file = tools::to_aligned(s->float_bytes);
    s->int8_file = tools::to_aligned(s->int8_bytes);
    s->float_view = *format::decode(s->float_file.span(), kPresetPaper);
    s->int8_view = *format::decode(s->int8_file.span(), kPresetPaper);
    s->image.h = kPresetPaper.input_h;
    s->image.w = kPresetPaper.input_w;
    s->image.bgr.resize(static_cast<std::size_t>(input_shape(kPresetPaper).count()));
    for (std::size_t i = 0; i < s->image.bgr.size(); ++i) s->image.bgr[i] = static_cast<uint8_t>((i * 7919u) >> 5);
    return s;
  }();
  return *p;
}

void BM_PaperFloatReference(benchmark::State& state) {
  Paper& p = paper();
  tools::AlignedBytes arena(FloatEngine::arena_bytes(kPresetPaper));
  FloatEngine e;
  if (!e.prepare(p.float_view, arena.span())) state.SkipWithError("prepare failed");
  Outputs o{};
  for (auto _ : state) {
    (void)e.run(p.image.view(), o);
    benchmark::DoNotOptimize(o);
  }
  state.counters["MACs"] = static_cast<double>(preset_macs(kPresetPaper));
}

void BM_PaperInt8Reference(benchmark::State& state) {
  Paper& p = paper();
  tools::AlignedBytes arena(Int8ReferenceEngine::arena_bytes(kPresetPaper));
  Int8ReferenceEngine e;
  if (!e.prepare(p.int8_view, arena.span())) state.SkipWithError("prepare failed");
  Outputs o{};
  for (auto _ : state) {
    (void)e.run(p.image.view(), o);
    benchmark::DoNotOptimize(o);
  }
}

void BM_PaperInt8Optimised(benchmark::State& state) {
  Paper& p = paper();
  tools::AlignedBytes arena(Int8Engine::arena_bytes(kPresetPaper));
  Int8Engine e;
  if (!e.prepare(p.int8_view, arena.span())) state.SkipWithError("prepare failed");
  Outputs o{};
  for (auto _ : state) {
    (void)e.run(p.image.view(), o);
    benchmark::DoNotOptimize(o);
  }
  state.SetItemsProcessed(state.iterations() * preset_macs(kPresetPaper));
}

// f405 preset (what canopy-fw runs in SITL autonomous mode): one whole int8 inference, random
// model of the preset (the shipped models have the same shapes, so the same cost).
void BM_F405Int8Optimised(benchmark::State& state) {
  static const std::vector<std::byte> bytes = tools::encode_int8_model(tools::random_int8_model(kPresetF405, kSeed));
  static const tools::AlignedBytes file = tools::to_aligned(bytes);
  const format::ModelView view = *format::decode(file.span(), kPresetF405);
  tools::Image img;
  img.h = kPresetF405.input_h;
  img.w = kPresetF405.input_w;
  img.bgr.resize(static_cast<std::size_t>(input_shape(kPresetF405).count()));
  for (std::size_t i = 0; i < img.bgr.size(); ++i) img.bgr[i] = static_cast<uint8_t>((i * 7919u) >> 5);
  tools::AlignedBytes arena(Int8Engine::arena_bytes(kPresetF405));
  Int8Engine e;
  if (!e.prepare(view, arena.span())) state.SkipWithError("prepare failed");
  Outputs o{};
  for (auto _ : state) {
    (void)e.run(img.view(), o);
    benchmark::DoNotOptimize(o);
  }
  state.SetItemsProcessed(state.iterations() * preset_macs(kPresetF405));
}

// The three conv layers of one tower only (compute-bound part): conv2 of the paper preset.
void BM_PaperConv2Optimised(benchmark::State& state) {
  const LayerSpec s = layer_spec(kPresetPaper, 0, 1);
  std::vector<int8_t> in(static_cast<std::size_t>(s.in.count()));
  for (std::size_t i = 0; i < in.size(); ++i) in[i] = static_cast<int8_t>(static_cast<int>((i * 131u) % 255u) - 127);
  std::vector<int8_t> w(static_cast<std::size_t>(s.weight_count()));
  for (std::size_t i = 0; i < w.size(); ++i) w[i] = static_cast<int8_t>(static_cast<int>((i * 37u) % 255u) - 127);
  std::vector<int32_t> bias(static_cast<std::size_t>(s.out_channels), 100);
  std::vector<int32_t> mult(bias.size(), 1 << 30);
  std::vector<int32_t> shift(bias.size(), -12);
  tools::AlignedBytes scratch(conv_scratch_bytes(s));
  std::vector<int8_t> out(static_cast<std::size_t>(s.out.count()));
  const opt::Requant q{bias.data(), mult.data(), shift.data(), -128, -128, 127};
  const int parts = opt::conv_row_parts(s);
  int64_t macs = 0;
  for (auto _ : state) {
    for (int r = 0; r < s.out.h; ++r) {
      macs += opt::conv_pool_row_optimised_int8(s, in.data(), -3, w.data(), q, r, 0, parts,
                                                scratch.span().data(), out.data());
    }
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(macs);
}

// Register-only peak loop of the kernel's MAC instructions: vpmaddwd + vpaddd, 8 independent
// accumulators; 8 x 16 = 128 MACs per iteration.
constexpr int64_t kPeakMacsPerIter = 128;
void BM_PeakVpmaddwdLoop(benchmark::State& state) {
#if defined(__AVX2__)
  constexpr int64_t kIters = 1 << 20;
  for (auto _ : state) {
    int64_t n = kIters;
    asm volatile(
        "vpxor %%ymm4, %%ymm4, %%ymm4\n\t"
        "vpxor %%ymm5, %%ymm5, %%ymm5\n\t"
        "vpxor %%ymm6, %%ymm6, %%ymm6\n\t"
        "vpxor %%ymm7, %%ymm7, %%ymm7\n\t"
        "vpxor %%ymm8, %%ymm8, %%ymm8\n\t"
        "vpxor %%ymm9, %%ymm9, %%ymm9\n\t"
        "vpxor %%ymm10, %%ymm10, %%ymm10\n\t"
        "vpxor %%ymm11, %%ymm11, %%ymm11\n\t"
        "vpcmpeqd %%ymm14, %%ymm14, %%ymm14\n\t"
        "vpcmpeqd %%ymm15, %%ymm15, %%ymm15\n\t"
        "1:\n\t"
        "vpmaddwd %%ymm15, %%ymm14, %%ymm0\n\t"
        "vpaddd %%ymm0, %%ymm4, %%ymm4\n\t"
        "vpmaddwd %%ymm15, %%ymm14, %%ymm1\n\t"
        "vpaddd %%ymm1, %%ymm5, %%ymm5\n\t"
        "vpmaddwd %%ymm15, %%ymm14, %%ymm2\n\t"
        "vpaddd %%ymm2, %%ymm6, %%ymm6\n\t"
        "vpmaddwd %%ymm15, %%ymm14, %%ymm3\n\t"
        "vpaddd %%ymm3, %%ymm7, %%ymm7\n\t"
        "vpmaddwd %%ymm15, %%ymm14, %%ymm0\n\t"
        "vpaddd %%ymm0, %%ymm8, %%ymm8\n\t"
        "vpmaddwd %%ymm15, %%ymm14, %%ymm1\n\t"
        "vpaddd %%ymm1, %%ymm9, %%ymm9\n\t"
        "vpmaddwd %%ymm15, %%ymm14, %%ymm2\n\t"
        "vpaddd %%ymm2, %%ymm10, %%ymm10\n\t"
        "vpmaddwd %%ymm15, %%ymm14, %%ymm3\n\t"
        "vpaddd %%ymm3, %%ymm11, %%ymm11\n\t"
        "dec %0\n\t"
        "jnz 1b\n\t"
        "vzeroupper\n\t"
        : "+r"(n)
        :
        : "xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7", "xmm8", "xmm9",
          "xmm10", "xmm11", "xmm14", "xmm15", "cc");
  }
  state.SetItemsProcessed(state.iterations() * kIters * kPeakMacsPerIter);
#else
  state.SkipWithError("peak loop needs AVX2");
#endif
}

BENCHMARK(BM_PaperFloatReference)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_PaperInt8Reference)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_PaperInt8Optimised)->Unit(benchmark::kMillisecond)->MinTime(1.0);
BENCHMARK(BM_F405Int8Optimised)->Unit(benchmark::kMicrosecond)->MinTime(1.0);
BENCHMARK(BM_PaperConv2Optimised)->Unit(benchmark::kMillisecond)->MinTime(1.0);
BENCHMARK(BM_PeakVpmaddwdLoop)->Unit(benchmark::kMillisecond)->MinTime(0.5);

// Keeps each run's seconds per iteration and items per second for the summary.
class Capture : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      if (r.iterations == 0) continue;
      const std::string name = r.benchmark_name();
      seconds[name] = r.cpu_accumulated_time / static_cast<double>(r.iterations);  // CPU: the host is shared
      auto it = r.counters.find("items_per_second");
      if (it != r.counters.end()) items_per_second[name] = it->second.value;
    }
    ConsoleReporter::ReportRuns(runs);
  }
  std::map<std::string, double> seconds;
  std::map<std::string, double> items_per_second;
};

double get(const std::map<std::string, double>& m, const std::string& k) {
  const auto it = m.find(k);
  return it == m.end() ? 0.0 : it->second;
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  std::printf("kernels: %s; paper preset MACs/inference %lld\n", Int8Engine::kernels(),
              static_cast<long long>(preset_macs(kPresetPaper)));
  Capture rep;
  benchmark::RunSpecifiedBenchmarks(&rep);
  const double f = get(rep.seconds, "BM_PaperFloatReference/iterations:3");
  const double r = get(rep.seconds, "BM_PaperInt8Reference/iterations:3");
  const double q = get(rep.seconds, "BM_PaperInt8Optimised/min_time:1.000");
  const double net = get(rep.items_per_second, "BM_PaperInt8Optimised/min_time:1.000");
  const double conv = get(rep.items_per_second, "BM_PaperConv2Optimised/min_time:1.000");
  const double peak = get(rep.items_per_second, "BM_PeakVpmaddwdLoop/min_time:0.500");
  constexpr double kAvx2CeilingMacPerCycle = 32.0;  // 2 x vpmaddwd (16 MACs) per cycle
  std::printf("\n== summary (one process, one core; CPU time per run) ==\n");
  if (f > 0 && q > 0) {
    std::printf("latency: float reference %.1f ms, int8 reference %.1f ms, int8 optimised %.2f ms\n",
                f * 1e3, r * 1e3, q * 1e3);
    std::printf("speed-up int8 optimised vs float reference: %.1fx (target >= 4x)\n", f / q);
  }
  if (peak > 0) {
    std::printf("peak vpmaddwd loop: %.1f GMAC/s (= %.0f MAC/cycle ceiling by construction)\n",
                peak / 1e9, kAvx2CeilingMacPerCycle);
    std::printf("int8 whole network: %.2f GMAC/s = %.1f%% of peak (~%.1f MAC/cycle)\n", net / 1e9,
                100.0 * net / peak, kAvx2CeilingMacPerCycle * net / peak);
    std::printf("int8 conv2 layer:   %.2f GMAC/s = %.1f%% of peak (~%.1f MAC/cycle)\n", conv / 1e9,
                100.0 * conv / peak, kAvx2CeilingMacPerCycle * conv / peak);
  }
  const Paper& p = paper();
  std::printf("model bytes: float32 %zu (%.1f MB), int8 %zu (%.1f MB), ratio %.2f\n",
              p.float_bytes.size(), static_cast<double>(p.float_bytes.size()) / 1e6,
              p.int8_bytes.size(), static_cast<double>(p.int8_bytes.size()) / 1e6,
              static_cast<double>(p.float_bytes.size()) / static_cast<double>(p.int8_bytes.size()));
  std::printf("arena bytes: float %zu, int8 reference %zu, int8 optimised %zu\n",
              float_arena_bytes(kPresetPaper), int8_reference_arena_bytes(kPresetPaper),
              int8_arena_bytes(kPresetPaper));
  benchmark::Shutdown();
  return 0;
}
