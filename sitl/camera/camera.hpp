// sitl/camera: software camera for SITL: casts one ray per pixel into a sitl/environments world
// and shades it (Lambert + ambient, sky gradient with sun glow, distance fog, procedural bark /
// foliage / grass / litter / snow / rock textures), producing 8-bit BGR frames (HWC, top row
// first). Host-only. The ray table is built once per configuration; render() writes into the
// caller's buffer and, after its first frames on a thread, allocates nothing (per-thread scratch
// for the per-frame primitive lists); deterministic (no noise that changes between frames).
// AsyncRenderer renders one frame at a time off the caller's thread (begin at the capture pose,
// finish later) so the render overlaps the caller's work; on a machine with more than one CPU it
// shares each frame's tiles between two threads. It never changes what is drawn.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <atomic>
#include <cstdint>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "sitl/environments/environments.hpp"

namespace canopy::sitl::camera {

struct CameraConfig {
  int width = 64;              // pixels, 1..4096
  int height = 64;             // pixels, 1..4096
  double hfov_deg = 90.0;      // horizontal field of view, (0, 170]
  double pitch_deg = 0.0;      // camera tilt relative to body +X, positive up, [-90, 90]
};

// Empty when the configuration is usable, else a message naming the bad field.
std::optional<std::string> validate(const CameraConfig& config);

class Camera;

// Per-frame state of a render split into a plan and tile shading (Camera::plan / shade_tiles):
// the pose, and the primitives in view binned into per-tile lists. Its storage grows on the first
// frames and is then reused (no allocation per frame once the lists reach their size).
class FramePlan {
 public:
  FramePlan();
  ~FramePlan();
  FramePlan(const FramePlan&) = delete;
  FramePlan& operator=(const FramePlan&) = delete;

 private:
  friend class Camera;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class Camera {
 public:
  // Precondition: validate(config) is empty (checked: an invalid config throws
  // std::invalid_argument with validate()'s message).
  explicit Camera(const CameraConfig& config);

  const CameraConfig& config() const { return config_; }
  std::size_t frame_bytes() const {
    return static_cast<std::size_t>(config_.width) * static_cast<std::size_t>(config_.height) * 3u;
  }

  // Renders the view of a camera on a body at position p (NED, m) with attitude q (body to
  // world), looking along body +X (pitched by pitch_deg). `bgr` must hold frame_bytes() bytes
  // (returns false and writes nothing otherwise).
  bool render(const env::Environment& world, const Eigen::Vector3d& p_ned, const Eigen::Quaterniond& q,
              std::span<uint8_t> bgr) const;

  // render() in two phases, for callers that share a frame between threads: plan() fills `plan`
  // for the pose (cost: one pass over the world's primitives), then shade_tiles() renders tiles
  // [begin, end) of the tile_count() tiles (row-major, 8x8 pixels) into `bgr`. Calls on
  // disjoint tile ranges may run concurrently on one plan (it is only read); a pixel's bytes
  // depend on nothing but the world and the pose, so any split gives render()'s frame. `world`
  // must outlive the plan's use; `bgr` must hold frame_bytes() (false, nothing written otherwise).
  void plan(const env::Environment& world, const Eigen::Vector3d& p_ned, const Eigen::Quaterniond& q,
            FramePlan& plan) const;
  bool shade_tiles(const FramePlan& plan, int begin, int end, std::span<uint8_t> bgr) const;
  int tile_count() const { return tiles_u_ * tiles_v_; }
  // Copies tile `tile`'s pixels from one frame buffer to another (both frame_bytes()).
  void copy_tile(int tile, std::span<const uint8_t> from, std::span<uint8_t> to) const;

 private:
  CameraConfig config_;
  std::vector<Eigen::Vector3f> rays_body_;   // unit directions in the body frame, row-major
  // Coherent rays: the image is cut into tiles of kTile x kTile pixels; tile column k spans
  // the rays between the planes through the camera centre and pixel-edge columns k*kTile and
  // (k+1)*kTile (likewise rows). Unit normals in the body frame, pointing towards larger u / v.
  // Per frame every primitive in range goes into the lists of the tiles whose column and row
  // strips it touches.
  int tiles_u_ = 0, tiles_v_ = 0;
  std::vector<Eigen::Vector3f> col_planes_, row_planes_;   // tiles_u_ + 1, tiles_v_ + 1
};

// One frame rendered off the caller's thread. begin() copies the pose and its time and starts
// rendering into a buffer of the renderer's own; finish() waits for that frame and returns it.
// The pixels depend only on the world and the pose passed to begin(), never on thread timing,
// so a caller that begins at simulated capture time t and calls finish() at t + latency
// publishes the same bytes as Camera::render() at t would. Two buffers: the frame returned by
// finish() stays valid (and is never written) until the next-but-one finish(). One frame in
// flight at a time; one caller thread (begin/finish/busy are not meant to race each other).
// The world must outlive the renderer and stay unchanged (Environment is const after
// generation). The threads start in the constructor and are joined in the destructor (after
// the frame in flight, if any, completes).
// With more than one CPU a helper thread shades tiles of the same frame into a buffer of its own
// (tiles handed out one at a time through an atomic counter); the worker copies the helper's
// finished tiles into the frame and shades itself any tile the helper has not finished shortly
// after the worker ran out of tiles (a descheduled helper delays a frame by about two tiles'
// work, never by a scheduler time slice). On Linux the helper's CPU affinity excludes the CPU the
// worker is on when a frame starts (checked every frame, changed only when that CPU changes).
class AsyncRenderer {
 public:
  struct Frame {
    uint64_t time_us = 0;              // the time passed to begin()
    Eigen::Vector3d p_ned{0, 0, 0};    // the pose it was rendered at
    Eigen::Quaterniond q{1, 0, 0, 0};
    std::span<const uint8_t> bgr;      // frame_bytes() bytes, HWC BGR
  };
  enum class BeginError : uint8_t { kNone, kBusy };

  // Precondition as Camera's (an invalid config throws std::invalid_argument).
  AsyncRenderer(const CameraConfig& config, const env::Environment& world);
  ~AsyncRenderer();
  AsyncRenderer(const AsyncRenderer&) = delete;
  AsyncRenderer& operator=(const AsyncRenderer&) = delete;

  const Camera& camera() const { return camera_; }
  std::size_t frame_bytes() const { return camera_.frame_bytes(); }
  // Starts rendering the view at (p, q), captured at time_us. kBusy (nothing started) while the
  // previous frame has not been collected with finish().
  BeginError begin(const Eigen::Vector3d& p_ned, const Eigen::Quaterniond& q, uint64_t time_us);
  // True between begin() and finish().
  bool in_flight() const { return in_flight_; }
  // Blocks until the frame begun last is rendered and returns it; nullopt when no frame is in
  // flight.
  std::optional<Frame> finish();
  uint64_t frames() const { return frames_; }   // frames finished so far
  // Tiles of finished frames shaded by the helper / taken back by the worker (tests, tuning;
  // read them between finish() and the next begin()).
  uint64_t helper_tiles() const { return helper_tiles_; }
  uint64_t reclaimed_tiles() const { return reclaimed_tiles_; }

 private:
  void run();
  void help();
  void render_job(const Frame& job, std::span<uint8_t> target);
  void place_helper();           // worker: the helper's affinity excludes the worker's CPU
  int helper_excluded_cpu_ = -1; // worker: the CPU excluded last

  Camera camera_;
  const env::Environment& world_;
  // Frame generation g (1, 2, ...) is planned into plan_[g % 2]: a helper still shading a tile
  // of g - 1 reads the other plan while the worker plans g.
  FramePlan plan_[2];
  // Tile hand-out: generation in the high 32 bits, next tile in the low 32 bits.
  std::atomic<uint64_t> work_{0};
  // Generation of the tile the helper is shading (0: none); set before it claims a tile.
  std::atomic<uint32_t> helper_active_{0};
  // Per tile: the generation whose pixels the helper finished in helper_buf_.
  std::unique_ptr<std::atomic<uint32_t>[]> helper_done_;
  std::vector<uint8_t> helper_buf_;   // the helper's tiles (frame layout)
  std::vector<uint8_t> mine_;         // worker: tiles it shaded itself this frame
  uint64_t helper_tiles_ = 0, reclaimed_tiles_ = 0;   // worker-side counts

  std::vector<uint8_t> buf_[2];
  int back_ = 0;                 // buffer the worker writes next (guarded by the protocol)
  Frame job_;                    // pose of the frame in flight
  bool in_flight_ = false;       // caller-side state
  uint64_t frames_ = 0;

  std::mutex mu_;
  std::condition_variable cv_;
  bool job_ready_ = false;       // guarded by mu_: a job waits for the worker
  bool job_done_ = false;        // guarded by mu_: the worker finished the job
  bool stop_ = false;            // guarded by mu_
  uint32_t help_gen_ = 0;        // guarded by mu_: latest generation opened to the helper
  std::condition_variable help_cv_;
  uint32_t gen_ = 0;             // worker: generation of the frame being rendered
  std::thread helper_;           // not started on a single-CPU machine
  std::thread worker_;           // last member: starts after everything above exists
};

// Writes a binary PPM (P6, RGB on disk) from a BGR buffer. Returns an error message on failure.
std::optional<std::string> write_ppm(const std::string& path, int width, int height,
                                     std::span<const uint8_t> bgr);

}  // namespace canopy::sitl::camera
