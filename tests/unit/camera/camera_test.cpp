// sitl/camera: configuration checks, determinism, what lands where in the image, PPM output.
#include "sitl/camera/camera.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>

namespace canopy::sitl::camera {
namespace {

using env::Environment;
using env::Kind;

struct Px {
  int b, g, r;
};
Px pixel(const std::vector<uint8_t>& f, int w, int u, int v) {
  const std::size_t i = (static_cast<std::size_t>(v) * static_cast<std::size_t>(w) + static_cast<std::size_t>(u)) * 3u;
  return {f[i], f[i + 1], f[i + 2]};
}

Eigen::Quaterniond yaw_q(double deg) {
  return Eigen::Quaterniond(Eigen::AngleAxisd(deg * 3.14159265358979 / 180.0, Eigen::Vector3d::UnitZ()));
}

TEST(Camera, ValidateNamesTheBadField) {
  EXPECT_FALSE(validate(CameraConfig{}).has_value());
  CameraConfig c;
  c.width = 0;
  ASSERT_TRUE(validate(c).has_value());
  EXPECT_NE(validate(c)->find("width"), std::string::npos);
  c = CameraConfig{};
  c.height = 5000;
  EXPECT_NE(validate(c)->find("height"), std::string::npos);
  c = CameraConfig{};
  c.hfov_deg = 180;
  EXPECT_NE(validate(c)->find("hfov"), std::string::npos);
  c = CameraConfig{};
  c.pitch_deg = std::nan("");
  EXPECT_NE(validate(c)->find("pitch"), std::string::npos);
  EXPECT_THROW(Camera{c}, std::invalid_argument);
}

TEST(Camera, RenderRefusesASmallBufferAndIsDeterministic) {
  const Environment w = Environment::generate(Kind::kForest, 1);
  const Camera cam(CameraConfig{64, 48, 90, 0});
  EXPECT_EQ(cam.frame_bytes(), 64u * 48u * 3u);
  std::vector<uint8_t> small(cam.frame_bytes() - 1, 7);
  EXPECT_FALSE(cam.render(w, w.spawn_ned(), Eigen::Quaterniond::Identity(), small));
  EXPECT_EQ(small.front(), 7);
  std::vector<uint8_t> a(cam.frame_bytes()), b(cam.frame_bytes());
  const Eigen::Vector3d p = w.spawn_ned() - Eigen::Vector3d(0, 0, 2);
  ASSERT_TRUE(cam.render(w, p, yaw_q(40), a));
  ASSERT_TRUE(cam.render(w, p, yaw_q(40), b));
  EXPECT_EQ(a, b);
  ASSERT_TRUE(cam.render(w, p, yaw_q(80), b));
  EXPECT_NE(a, b) << "turning must change the view";
}

TEST(Camera, LevelCameraInTheFieldSeesSkyAboveAndGrassBelow) {
  const Environment w = Environment::generate(Kind::kPlain, 1);
  const Camera cam(CameraConfig{64, 64, 90, 0});
  std::vector<uint8_t> f(cam.frame_bytes());
  ASSERT_TRUE(cam.render(w, Eigen::Vector3d(0, 0, -2), yaw_q(123), f));
  for (int u = 0; u < 64; u += 9) {
    const Px sky = pixel(f, 64, u, 2), grass = pixel(f, 64, u, 60);
    EXPECT_GT(sky.b, sky.r) << u;          // blue sky
    EXPECT_GT(grass.g, grass.r) << u;      // green grass
    EXPECT_GT(grass.g, grass.b) << u;
  }
}

TEST(Camera, PitchOffsetTiltsTheView) {
  const Environment w = Environment::generate(Kind::kPlain, 1);
  const Camera down(CameraConfig{32, 32, 60, -60});
  const Camera up(CameraConfig{32, 32, 60, 60});
  std::vector<uint8_t> a(down.frame_bytes()), b(up.frame_bytes());
  ASSERT_TRUE(down.render(w, Eigen::Vector3d(0, 0, -2), Eigen::Quaterniond::Identity(), a));
  ASSERT_TRUE(up.render(w, Eigen::Vector3d(0, 0, -2), Eigen::Quaterniond::Identity(), b));
  const Px top_down = pixel(a, 32, 16, 1), bottom_up = pixel(b, 32, 16, 30);
  EXPECT_GT(top_down.g, top_down.b) << "camera pitched down sees grass even at the top row";
  EXPECT_GT(bottom_up.b, bottom_up.g) << "camera pitched up sees sky even at the bottom row";
}

TEST(Camera, TrunkAppearsAtItsProjectedColumn) {
  const Environment w = Environment::generate(Kind::kForest, 4);
  const env::Primitive* trunk = nullptr;
  for (const env::Primitive& p : w.primitives()) {
    if (p.role == env::Role::kTrunk && p.radius > 0.35f && std::fabs(p.a.x()) < 30 && std::fabs(p.a.y()) < 30) { trunk = &p; break; }
  }
  ASSERT_NE(trunk, nullptr);
  // Camera 1.5 m south of the trunk surface, yawed 20 deg to the right (east): the trunk lies
  // 20 deg to the left of the optical axis -> column W/2 - f tan(20 deg).
  constexpr int kW = 96;
  const Camera cam(CameraConfig{kW, 64, 90, 0});
  const double g = w.ground_height(trunk->a.x(), trunk->a.y());
  const Eigen::Vector3d p(trunk->a.x() - trunk->radius - 1.5, trunk->a.y(), -(g + 2.5));
  std::vector<uint8_t> f(cam.frame_bytes());
  ASSERT_TRUE(cam.render(w, p, yaw_q(20), f));
  const double fpx = 0.5 * kW / std::tan(45.0 * 3.14159265358979 / 180.0);
  const int col = static_cast<int>(std::lround(0.5 * kW - fpx * std::tan(20.0 * 3.14159265358979 / 180.0)));
  const Px at = pixel(f, kW, col, 32);
  // Bark is brown: red over blue, and darker than the fog.
  EXPECT_GT(at.r, at.b);
  EXPECT_LT(at.r + at.g + at.b, 3 * 140);
  // A frame without that trunk's direction in view differs there.
  std::vector<uint8_t> g2(cam.frame_bytes());
  ASSERT_TRUE(cam.render(w, p, yaw_q(-60), g2));
  const Px away = pixel(g2, kW, col, 32);
  EXPECT_NE(at.r * 65536 + at.g * 256 + at.b, away.r * 65536 + away.g * 256 + away.b);
}

TEST(Camera, EveryEnvironmentRendersAtBothPresetSizes) {
  for (Kind k : {Kind::kForest, Kind::kMountain, Kind::kPlain}) {
    const Environment w = Environment::generate(k, 2);
    // The paper size once (forest) keeps the test fast under ASan; f405 size everywhere.
    for (int side : {64, 224}) {
      if (side == 224 && k != Kind::kForest) continue;
      const Camera cam(CameraConfig{side, side, 90, 0});
      std::vector<uint8_t> f(cam.frame_bytes(), 0);
      ASSERT_TRUE(cam.render(w, w.spawn_ned() - Eigen::Vector3d(0, 0, 2), yaw_q(15), f));
      // Not a flat image: a real scene has contrast.
      int lo = 255, hi = 0;
      for (uint8_t v : f) { lo = std::min(lo, static_cast<int>(v)); hi = std::max(hi, static_cast<int>(v)); }
      EXPECT_GT(hi - lo, 60) << env::kind_name(k) << " " << side;
    }
  }
}

TEST(Camera, WritePpmStoresRgbWithAHeader) {
  const std::vector<uint8_t> bgr = {1, 2, 3, 4, 5, 6};   // two pixels
  const std::string path = ::testing::TempDir() + "camera_test.ppm";
  ASSERT_FALSE(write_ppm(path, 2, 1, bgr).has_value());
  std::ifstream in(path, std::ios::binary);
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(data, std::string("P6\n2 1\n255\n") + std::string("\x03\x02\x01\x06\x05\x04", 6));
  EXPECT_TRUE(write_ppm(path, 3, 1, bgr).has_value()) << "too small a buffer is an error";
  EXPECT_TRUE(write_ppm("/nonexistent-dir/x.ppm", 2, 1, bgr).has_value());
  std::remove(path.c_str());
}

}  // namespace
}  // namespace canopy::sitl::camera
