// Camera rendering on a worker thread, tiles shared with a helper thread (see camera.hpp,
// AsyncRenderer).
#include "sitl/camera/camera.hpp"

#include <thread>

namespace canopy::sitl::camera {

namespace {
constexpr uint64_t kTileMask = 0xFFFFFFFFu;   // low half of AsyncRenderer::work_: next tile
constexpr int kGenShift = 32;                 // high half: generation
}  // namespace

AsyncRenderer::AsyncRenderer(const CameraConfig& config, const env::Environment& world)
    : camera_(config), world_(world) {
  for (auto& b : buf_) b.assign(camera_.frame_bytes(), 0);
  // Generation 0 is never shaded: a helper that looks before the first frame finds no tile.
  work_.store(static_cast<uint64_t>(camera_.tile_count()), std::memory_order_relaxed);
  if (std::thread::hardware_concurrency() > 1) helper_ = std::thread([this] { help(); });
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

void AsyncRenderer::take_tiles(uint32_t gen, std::span<uint8_t> target) {
  const auto n = static_cast<uint64_t>(camera_.tile_count());
  uint64_t w = work_.load(std::memory_order_acquire);
  for (;;) {
    // Claim the next tile of this generation, if any is left (a failed exchange reloads w).
    if ((w >> kGenShift) != gen || (w & kTileMask) >= n) return;
    if (!work_.compare_exchange_weak(w, w + 1, std::memory_order_acq_rel, std::memory_order_acquire)) continue;
    const int tile = static_cast<int>(w & kTileMask);
    camera_.shade_tiles(plan_, tile, tile + 1, target);
    tiles_done_.fetch_add(1, std::memory_order_release);
    w = work_.load(std::memory_order_acquire);
  }
}

void AsyncRenderer::run() {
  std::unique_lock<std::mutex> lock(mu_);
  uint32_t gen = 0;
  for (;;) {
    cv_.wait(lock, [this] { return stop_ || job_ready_; });
    if (job_ready_) {   // a frame begun before the stop request is still rendered
      job_ready_ = false;
      const Frame job = job_;
      const int target = back_;
      lock.unlock();
      camera_.plan(world_, job.p_ned, job.q, plan_);
      // Open the frame's tiles to the helper: plan, target and counters first, then work_.
      ++gen;
      tiles_done_.store(0, std::memory_order_relaxed);
      work_.store(static_cast<uint64_t>(gen) << kGenShift, std::memory_order_release);
      if (helper_.joinable()) {
        {
          const std::lock_guard<std::mutex> hl(mu_);
          help_gen_ = gen;
          shade_target_ = buf_[target];
        }
        help_cv_.notify_one();
      }
      take_tiles(gen, buf_[target]);
      // Every tile is claimed; wait for the helper's last one (at most one tile's work).
      while (tiles_done_.load(std::memory_order_acquire) < camera_.tile_count()) std::this_thread::yield();
      lock.lock();
      job_done_ = true;
      cv_.notify_all();
      continue;
    }
    return;
  }
}

void AsyncRenderer::help() {
  std::unique_lock<std::mutex> lock(mu_);
  uint32_t seen = 0;
  for (;;) {
    help_cv_.wait(lock, [&] { return stop_ || help_gen_ != seen; });
    if (stop_) return;
    seen = help_gen_;
    const std::span<uint8_t> target = shade_target_;
    lock.unlock();
    take_tiles(seen, target);
    lock.lock();
  }
}

}  // namespace canopy::sitl::camera
