// sitl/camera AsyncRenderer: frames equal the synchronous render of the pose given to begin(),
// whatever the caller does meanwhile; one frame in flight; a returned frame is never written
// while the next one renders; clean shutdown with a frame in flight; exact frames while busy
// threads starve the worker and its helper.
#include "sitl/camera/camera.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <thread>
#include <vector>

namespace canopy::sitl::camera {
namespace {

using env::Environment;
using env::Kind;

struct Pose {
  Eigen::Vector3d p;
  Eigen::Quaterniond q;
};

// A walk through the world with yaw, pitch and roll so that every frame differs.
Pose pose_at(const Environment& w, int k) {
  const double a = 0.21 * k;
  const double n = 6.0 * std::cos(a), e = 6.0 * std::sin(a);
  const Eigen::Vector3d p(n, e, -(w.ground_height(n, e) + 1.5 + 0.3 * std::sin(3 * a)));
  const Eigen::Quaterniond q = Eigen::AngleAxisd(a + 1.0, Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(0.1 * std::sin(2 * a), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(0.15 * std::cos(a), Eigen::Vector3d::UnitX());
  return {p, q};
}

std::vector<uint8_t> sync_render(const Camera& cam, const Environment& w, const Pose& pose) {
  std::vector<uint8_t> f(cam.frame_bytes());
  EXPECT_TRUE(cam.render(w, pose.p, pose.q, f));
  return f;
}

TEST(CameraAsync, FramesEqualTheSynchronousRenderOfTheBegunPoseWhateverTheTiming) {
  for (Kind kind : {Kind::kForest, Kind::kMountain}) {
    const Environment w = Environment::generate(kind, 3);
    const CameraConfig cfg{64, 48, 90, 10};
    AsyncRenderer r(cfg, w);
    const Camera ref(cfg);
    for (int k = 0; k < 8; ++k) {
      const Pose pose = pose_at(w, k);
      ASSERT_EQ(r.begin(pose.p, pose.q, 1000u * static_cast<uint64_t>(k)), AsyncRenderer::BeginError::kNone);
      EXPECT_TRUE(r.in_flight());
      // Vary what the caller does meanwhile: collect at once, sleep, or render itself.
      if (k % 3 == 1) std::this_thread::sleep_for(std::chrono::milliseconds(2));
      std::vector<uint8_t> expected = sync_render(ref, w, pose);
      if (k % 3 == 2) expected = sync_render(ref, w, pose);
      const auto f = r.finish();
      ASSERT_TRUE(f.has_value());
      EXPECT_FALSE(r.in_flight());
      EXPECT_EQ(f->time_us, 1000u * static_cast<uint64_t>(k));
      EXPECT_EQ(f->p_ned, pose.p);
      ASSERT_EQ(f->bgr.size(), r.frame_bytes());
      EXPECT_TRUE(std::equal(f->bgr.begin(), f->bgr.end(), expected.begin())) << env::kind_name(kind) << " frame " << k;
    }
    EXPECT_EQ(r.frames(), 8u);
  }
}

// The helper thread's tiles are copied in or, when it is slow, shaded again by the worker: with
// busy threads competing for every CPU (so either thread may be descheduled mid-tile) the frames
// still equal the synchronous render.
TEST(CameraAsync, FramesStayExactWhileBusyThreadsStarveTheRenderer) {
  const Environment w = Environment::generate(Kind::kForest, 4);
  const CameraConfig cfg{64, 48, 90, 0};
  AsyncRenderer r(cfg, w);
  const Camera ref(cfg);
  std::atomic<bool> stop{false};
  std::vector<std::thread> busy;
  // As many busy threads as CPUs, at least 2 (both render threads starved), at most 4 (a big
  // CI machine is shared).
  const unsigned n_busy = std::clamp(std::thread::hardware_concurrency(), 2u, 4u);
  for (unsigned i = 0; i < n_busy; ++i) {
    busy.emplace_back([&stop] {
      volatile uint64_t x = 0;
      while (!stop.load(std::memory_order_relaxed)) x = x + 1;
    });
  }
  constexpr int kFrames = 10;
  for (int k = 0; k < kFrames; ++k) {
    const Pose pose = pose_at(w, 3 * k);
    ASSERT_EQ(r.begin(pose.p, pose.q, static_cast<uint64_t>(k)), AsyncRenderer::BeginError::kNone);
    const std::vector<uint8_t> expected = sync_render(ref, w, pose);
    const auto f = r.finish();
    ASSERT_TRUE(f.has_value());
    EXPECT_TRUE(std::equal(f->bgr.begin(), f->bgr.end(), expected.begin())) << "frame " << k;
  }
  stop = true;
  for (auto& t : busy) t.join();
  // Tiles counted once each: the helper's copied in, or taken back by the worker.
  EXPECT_LE(r.helper_tiles() + r.reclaimed_tiles(), static_cast<uint64_t>(kFrames * r.camera().tile_count()));
}

TEST(CameraAsync, OneFrameInFlightAndFinishWithoutBeginIsEmpty) {
  const Environment w = Environment::generate(Kind::kPlain, 1);
  AsyncRenderer r(CameraConfig{32, 32, 90, 0}, w);
  EXPECT_FALSE(r.finish().has_value());
  const Pose a = pose_at(w, 1), b = pose_at(w, 5);
  ASSERT_EQ(r.begin(a.p, a.q, 10), AsyncRenderer::BeginError::kNone);
  EXPECT_EQ(r.begin(b.p, b.q, 20), AsyncRenderer::BeginError::kBusy);
  const auto f = r.finish();
  ASSERT_TRUE(f.has_value());
  EXPECT_EQ(f->time_us, 10u) << "the refused begin must not replace the frame in flight";
  EXPECT_EQ(f->p_ned, a.p);
  EXPECT_FALSE(r.finish().has_value());
  EXPECT_EQ(r.frames(), 1u);
}

TEST(CameraAsync, AReturnedFrameIsNotWrittenWhileTheNextOneRenders) {
  const Environment w = Environment::generate(Kind::kForest, 2);
  const CameraConfig cfg{64, 64, 90, 0};
  AsyncRenderer r(cfg, w);
  const Camera ref(cfg);
  Pose pose = pose_at(w, 0);
  ASSERT_EQ(r.begin(pose.p, pose.q, 0), AsyncRenderer::BeginError::kNone);
  auto prev = r.finish();
  ASSERT_TRUE(prev.has_value());
  for (int k = 1; k < 6; ++k) {
    const std::vector<uint8_t> held(prev->bgr.begin(), prev->bgr.end());
    const Pose next = pose_at(w, k);
    ASSERT_EQ(r.begin(next.p, next.q, static_cast<uint64_t>(k)), AsyncRenderer::BeginError::kNone);
    // Read the held frame while the worker renders the next one (a race here is what
    // sanitizers and the byte comparison would catch).
    for (int rep = 0; rep < 3; ++rep) {
      EXPECT_TRUE(std::equal(prev->bgr.begin(), prev->bgr.end(), held.begin())) << "frame " << k - 1 << " torn";
    }
    auto cur = r.finish();
    ASSERT_TRUE(cur.has_value());
    EXPECT_NE(cur->bgr.data(), prev->bgr.data()) << "consecutive frames must use different buffers";
    EXPECT_TRUE(std::equal(cur->bgr.begin(), cur->bgr.end(), sync_render(ref, w, next).begin())) << "frame " << k;
    prev = cur;
  }
}

TEST(CameraAsync, DestroyingWithAFrameInFlightWaitsForItAndExits) {
  const Environment w = Environment::generate(Kind::kMountain, 1);
  for (int k = 0; k < 3; ++k) {
    AsyncRenderer r(CameraConfig{48, 48, 90, 0}, w);
    const Pose pose = pose_at(w, k);
    ASSERT_EQ(r.begin(pose.p, pose.q, 0), AsyncRenderer::BeginError::kNone);
  }
  AsyncRenderer idle(CameraConfig{8, 8, 90, 0}, w);   // never used: must also shut down
  SUCCEED();
}

TEST(CameraAsync, InvalidConfigThrowsLikeCamera) {
  const Environment w = Environment::generate(Kind::kPlain, 1);
  EXPECT_THROW(AsyncRenderer(CameraConfig{0, 8, 90, 0}, w), std::invalid_argument);
}

}  // namespace
}  // namespace canopy::sitl::camera
