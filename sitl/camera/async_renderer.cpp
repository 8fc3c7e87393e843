// Camera rendering on a worker thread (see camera.hpp, AsyncRenderer).
#include "sitl/camera/camera.hpp"

namespace canopy::sitl::camera {

AsyncRenderer::AsyncRenderer(const CameraConfig& config, const env::Environment& world)
    : camera_(config), world_(world) {
  for (auto& b : buf_) b.assign(camera_.frame_bytes(), 0);
  worker_ = std::thread([this] { run(); });
}

AsyncRenderer::~AsyncRenderer() {
  {
    const std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  worker_.join();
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

void AsyncRenderer::run() {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    cv_.wait(lock, [this] { return stop_ || job_ready_; });
    if (job_ready_) {   // a frame begun before the stop request is still rendered
      job_ready_ = false;
      const Frame job = job_;
      const int target = back_;
      lock.unlock();
      camera_.render(world_, job.p_ned, job.q, buf_[target]);
      lock.lock();
      job_done_ = true;
      cv_.notify_all();
      continue;
    }
    return;
  }
}

}  // namespace canopy::sitl::camera
