// Camera rendering on a worker thread, tiles shared with a helper thread (see camera.hpp,
// AsyncRenderer).
#include "sitl/camera/camera.hpp"

#include <algorithm>
#if defined(__linux__)
#include <pthread.h>
#include <sched.h>
#endif
#include <chrono>
#include <thread>

namespace canopy::sitl::camera {

namespace {
constexpr uint64_t kTileMask = 0xFFFFFFFFu;   // low half of AsyncRenderer::work_: next tile
constexpr int kGenShift = 32;                 // high half: generation
// How long the worker waits for the helper's last tile before shading it itself: this many
// times the worker's own mean time per tile in the same frame, and at least kMinGrace.
constexpr double kGraceTiles = 2.0;
constexpr std::chrono::microseconds kMinGrace{20};

uint64_t closed_work(uint32_t gen, int tiles) {   // generation gen with every tile handed out
  return (static_cast<uint64_t>(gen) << kGenShift) | static_cast<uint64_t>(tiles);
}
}  // namespace

AsyncRenderer::AsyncRenderer(const CameraConfig& config, const env::Environment& world)
    : camera_(config), world_(world) {
  for (auto& b : buf_) b.assign(camera_.frame_bytes(), 0);
  const auto tiles = static_cast<std::size_t>(camera_.tile_count());
  work_.store(closed_work(0, camera_.tile_count()), std::memory_order_relaxed);
  mine_.assign(tiles, 0);
  if (std::thread::hardware_concurrency() > 1) {
    helper_buf_.assign(camera_.frame_bytes(), 0);
    helper_done_ = std::make_unique<std::atomic<uint32_t>[]>(tiles);
    for (std::size_t t = 0; t < tiles; ++t) helper_done_[t].store(0, std::memory_order_relaxed);
    helper_ = std::thread([this] { help(); });
  }
  worker_ = std::thread([this] { run(); });
}

AsyncRenderer::~AsyncRenderer() {
  {
    const std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  help_cv_.notify_all();
  worker_.join();
  if (helper_.joinable()) helper_.join();
}

AsyncRenderer::BeginError AsyncRenderer::begin(const Eigen::Vector3d& p_ned, const Eigen::Quaterniond& q,
                                               uint64_t time_us) {
  if (in_flight_) return BeginError::kBusy;
  {
    const std::lock_guard<std::mutex> lock(mu_);
    job_.time_us = time_us;
    job_.p_ned = p_ned;
    job_.q = q;
    job_.bgr = {};
    job_ready_ = true;
  }
  cv_.notify_all();
  in_flight_ = true;
  return BeginError::kNone;
}

std::optional<AsyncRenderer::Frame> AsyncRenderer::finish() {
  if (!in_flight_) return std::nullopt;
  Frame f;
  {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [this] { return job_done_; });
    job_done_ = false;
    f = job_;
  }
  f.bgr = buf_[back_];
  back_ ^= 1;
  in_flight_ = false;
  ++frames_;
  return f;
}

// Worker side of one frame (called without mu_ held).
void AsyncRenderer::render_job(const Frame& job, std::span<uint8_t> target) {
  const int n = camera_.tile_count();
  const uint32_t g = ++gen_;
  FramePlan& plan = plan_[g % 2];
  if (!helper_.joinable()) {
    camera_.plan(world_, job.p_ned, job.q, plan);
    camera_.shade_tiles(plan, 0, n, target);
    return;
  }
  // plan_[g % 2] last served generation g - 2; the helper may still be inside one of its tiles
  // only if it claimed it before g - 1 opened (seq_cst: a later claim of g - 2 fails).
  if (g > 2) {
    while (helper_active_.load() == g - 2) std::this_thread::yield();
  }
  // Keep the helper off the worker's CPU, so that it wakes where the other work is (on a
  // machine where the simulator and firmware busy-poll a CPU each, the scheduler would otherwise
  // often queue it behind the worker on the worker's own CPU).
  place_helper();
  // Wake the helper first: its wake-up overlaps the plan (it waits for the tiles to open).
  {
    const std::lock_guard<std::mutex> lock(mu_);
    help_gen_ = g;
  }
  help_cv_.notify_one();
  camera_.plan(world_, job.p_ned, job.q, plan);
  work_.store(static_cast<uint64_t>(g) << kGenShift);   // opens the tiles (plan written before)

  const auto t0 = std::chrono::steady_clock::now();
  int own = 0;
  uint64_t w = work_.load();
  while ((w & kTileMask) < static_cast<uint64_t>(n)) {
    if (!work_.compare_exchange_weak(w, w + 1)) continue;
    const auto tile = static_cast<int>(w & kTileMask);
    camera_.shade_tiles(plan, tile, tile + 1, target);
    mine_[static_cast<std::size_t>(tile)] = 1;
    ++own;
    w = work_.load();
  }
  // Every tile is handed out. Collect the helper's (at most one still being shaded); one it
  // has not finished within the grace period is shaded here instead.
  const auto spent = std::chrono::steady_clock::now() - t0;
  const auto grace = std::max<std::chrono::steady_clock::duration>(
      kMinGrace, std::chrono::duration_cast<std::chrono::steady_clock::duration>(spent * kGraceTiles / std::max(own, 1)));
  for (int t = 0; t < n; ++t) {
    const auto ti = static_cast<std::size_t>(t);
    if (mine_[ti]) {
      mine_[ti] = 0;
      continue;
    }
    const auto deadline = std::chrono::steady_clock::now() + grace;
    bool done = helper_done_[ti].load(std::memory_order_acquire) == g;
    while (!done && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::yield();
      done = helper_done_[ti].load(std::memory_order_acquire) == g;
    }
    if (done) {
      camera_.copy_tile(t, helper_buf_, target);
      ++helper_tiles_;
    } else {
      camera_.shade_tiles(plan, t, t + 1, target);
      ++reclaimed_tiles_;
    }
  }
}

void AsyncRenderer::place_helper() {
#if defined(__linux__)
  const int cpu = sched_getcpu();
  if (cpu < 0 || cpu == helper_excluded_cpu_) return;
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  if (sched_getaffinity(0, sizeof allowed, &allowed) != 0) return;
  CPU_CLR(cpu, &allowed);
  if (CPU_COUNT(&allowed) == 0) return;   // the worker may only run here: leave the helper free
  if (pthread_setaffinity_np(helper_.native_handle(), sizeof allowed, &allowed) == 0) helper_excluded_cpu_ = cpu;
#endif
}

void AsyncRenderer::run() {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    cv_.wait(lock, [this] { return stop_ || job_ready_; });
    if (job_ready_) {   // a frame begun before the stop request is still rendered
      job_ready_ = false;
      const Frame job = job_;
      const int target = back_;
      lock.unlock();
      render_job(job, buf_[target]);
      lock.lock();
      job_done_ = true;
      cv_.notify_all();
      continue;
    }
    return;
  }
}

void AsyncRenderer::help() {
  const int n = camera_.tile_count();
  std::unique_lock<std::mutex> lock(mu_);
  uint32_t seen = 0;
  for (;;) {
    help_cv_.wait(lock, [&] { return stop_ || help_gen_ != seen; });
    if (stop_) return;
    seen = help_gen_;
    lock.unlock();
    // The worker opens generation `seen` once its plan is ready (it always does, also when
    // stopping): until then the tiles on offer are an older, closed generation's.
    while ((work_.load() >> kGenShift) < seen) std::this_thread::yield();
    // Claim tiles of the current generation while any is left. helper_active_ is set before
    // the claim (seq_cst), so the worker never re-plans a generation whose tile is being shaded.
    for (;;) {
      uint64_t w = work_.load();
      const auto g = static_cast<uint32_t>(w >> kGenShift);
      if ((w & kTileMask) >= static_cast<uint64_t>(n)) break;
      helper_active_.store(g);
      if (!work_.compare_exchange_strong(w, w + 1)) {
        helper_active_.store(0);
        continue;
      }
      const auto tile = static_cast<int>(w & kTileMask);
      camera_.shade_tiles(plan_[g % 2], tile, tile + 1, helper_buf_);
      helper_done_[static_cast<std::size_t>(tile)].store(g, std::memory_order_release);
      helper_active_.store(0);
    }
    lock.lock();
  }
}

}  // namespace canopy::sitl::camera
