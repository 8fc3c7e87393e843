// Camera render cost per frame: each environment at the f405 input size (64x64) and the paper
// size (224x224), 90 deg FOV, 2 m above ground, the pose walking along a loop around the spawn
// point so that every view differs. Budget: ~1 ms per f405 frame (20 Hz camera + network must
// keep headless SITL above 50x real time).
//   build/<dir>/bench/camera/camera_bench --benchmark_min_time=0.5
// Profile (one line): valgrind --tool=callgrind --toggle-collect='*Camera::render*'
//   build/<dir>/bench/camera/camera_bench --benchmark_filter='BM_Render/0/64'
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "sitl/camera/camera.hpp"

namespace {

using namespace canopy::sitl;

void BM_Render(benchmark::State& state) {
  const auto kind = static_cast<env::Kind>(state.range(0));
  const int side = static_cast<int>(state.range(1));
  const env::Environment w = env::Environment::generate(kind, 1);
  const camera::Camera cam(camera::CameraConfig{side, side, 90.0, 0.0});
  std::vector<uint8_t> frame(cam.frame_bytes());
  int k = 0;
  for (auto _ : state) {
    const double a = 0.013 * k;
    const double n = 12.0 * std::cos(a), e = 12.0 * std::sin(a);
    const Eigen::Vector3d p(n, e, -(w.ground_height(n, e) + 2.0));
    const Eigen::Quaterniond q(Eigen::AngleAxisd(a + 1.7 + 0.4 * std::sin(5 * a), Eigen::Vector3d::UnitZ()));
    cam.render(w, p, q, frame);
    benchmark::DoNotOptimize(frame.data());
    ++k;
  }
  state.SetLabel(std::string(env::kind_name(kind)) + " " + std::to_string(side) + "x" + std::to_string(side));
  state.counters["px/s"] = benchmark::Counter(static_cast<double>(side) * side, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Render)
    ->ArgsProduct({{0, 1, 2}, {64, 224}})
    ->Unit(benchmark::kMillisecond);

// camera::AsyncRenderer: the same 64x64 walk, begin() then finish() at once. The CPU column is
// what the calling (simulator) thread pays per frame: only the hand-over, the render runs on the
// renderer's own threads (worker + helper sharing the tiles on a multi-CPU machine, so the wall
// time per frame can be below BM_Render's). The ProcessCPU variant counts every thread.
void BM_Async(benchmark::State& state) {
  const auto kind = static_cast<env::Kind>(state.range(0));
  const env::Environment w = env::Environment::generate(kind, 1);
  camera::AsyncRenderer r(camera::CameraConfig{64, 64, 90.0, 0.0}, w);
  int k = 0;
  for (auto _ : state) {
    const double a = 0.013 * k;
    const double n = 12.0 * std::cos(a), e = 12.0 * std::sin(a);
    const Eigen::Vector3d p(n, e, -(w.ground_height(n, e) + 2.0));
    const Eigen::Quaterniond q(Eigen::AngleAxisd(a + 1.7 + 0.4 * std::sin(5 * a), Eigen::Vector3d::UnitZ()));
    r.begin(p, q, static_cast<uint64_t>(k));
    auto f = r.finish();
    benchmark::DoNotOptimize(f->bgr.data());
    ++k;
  }
  state.SetLabel(std::string(env::kind_name(kind)) + " 64x64 async");
  // Tiles per frame the helper thread shaded, and those the worker took back from a slow helper.
  const auto frames = static_cast<double>(std::max<uint64_t>(r.frames(), 1));
  state.counters["helper_tiles"] = static_cast<double>(r.helper_tiles()) / frames;
  state.counters["reclaimed"] = static_cast<double>(r.reclaimed_tiles()) / frames;
}
BENCHMARK(BM_Async)->DenseRange(0, 2)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Async)->Name("BM_AsyncProcessCPU")->DenseRange(0, 2)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);

void BM_Generate(benchmark::State& state) {
  const auto kind = static_cast<env::Kind>(state.range(0));
  uint64_t seed = 1;
  for (auto _ : state) {
    env::Environment w = env::Environment::generate(kind, seed++);
    benchmark::DoNotOptimize(w.primitives().data());
  }
  state.SetLabel(env::kind_name(kind));
}
BENCHMARK(BM_Generate)->DenseRange(0, 2)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
