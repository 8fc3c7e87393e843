// sitl/camera: the optimised renderer draws what the original one drew. The reference below is
// a frozen copy of the first renderer's shading (sky, fog, lighting, procedural textures; kept
// here verbatim so later speed work in camera.cpp cannot drift unnoticed) over a brute-force
// ray cast: every primitive tested on every ray, and the ground found by a fine fixed-step
// march refined by bisection. Frames of every world from several poses (yaw, pitch, roll,
// camera tilt) are compared per pixel: the mean difference must stay at noise level and only a
// few silhouette pixels (a ray grazing an edge) may differ by more than a few grey levels.
#include "sitl/camera/camera.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace canopy::sitl::camera {
namespace {

// ---- frozen reference shading (copied from the first camera.cpp; do not optimise) ----------
namespace ref {

using V3 = Eigen::Vector3f;
using env::Material;

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;
constexpr int kMaxSide = 4096;

// Per-environment look: sky, fog, light and the base colour (RGB 0..1) of every material.
struct Look {
  V3 zenith, horizon;        // sky gradient; fog blends towards the horizon colour
  float fog_m;               // e-folding distance of the fog
  float range_m;             // rays stop here (fog leaves < 2 % of the surface colour)
  V3 sun;                    // unit vector towards the sun (NED)
  float sun_gain, ambient;
  float canopy_shade;        // light left under a canopy (everything but the foliage); 1: none
  V3 material[env::kMaterialCount];
};

V3 rgb(int r, int g, int b) { return V3(static_cast<float>(r), static_cast<float>(g), static_cast<float>(b)) / 255.0f; }

Look make_look(env::Kind kind) {
  Look l{};
  // Defaults shared by every world.
  l.canopy_shade = 1.0f;
  l.material[static_cast<int>(Material::kBark)] = rgb(92, 62, 42);
  l.material[static_cast<int>(Material::kFoliage)] = rgb(44, 92, 34);
  l.material[static_cast<int>(Material::kPine)] = rgb(28, 66, 36);
  l.material[static_cast<int>(Material::kBush)] = rgb(62, 110, 40);
  l.material[static_cast<int>(Material::kRock)] = rgb(122, 118, 114);
  l.material[static_cast<int>(Material::kMetal)] = rgb(228, 230, 234);
  l.material[static_cast<int>(Material::kWood)] = rgb(110, 80, 52);
  l.material[static_cast<int>(Material::kLitter)] = rgb(96, 78, 48);
  l.material[static_cast<int>(Material::kGrass)] = rgb(78, 138, 50);
  l.material[static_cast<int>(Material::kSnow)] = rgb(236, 240, 248);
  l.material[static_cast<int>(Material::kStone)] = rgb(104, 98, 94);
  switch (kind) {
    case env::Kind::kForest:
    case env::Kind::kHillForest:   // the same forest on a hillside: the same look
    case env::Kind::kUnderstorey:  // the same forest with young trees: the same look
      l.zenith = rgb(150, 185, 215);
      l.horizon = rgb(150, 168, 160);
      l.fog_m = 24.0f;
      l.sun = V3(0.35f, 0.25f, -0.90f).normalized();
      l.sun_gain = 0.55f;
      l.ambient = 0.45f;
      l.canopy_shade = 0.78f;
      break;
    case env::Kind::kMountain:
      l.zenith = rgb(70, 120, 205);
      l.horizon = rgb(200, 214, 232);
      l.fog_m = 110.0f;
      l.sun = V3(0.45f, -0.35f, -0.55f).normalized();
      l.sun_gain = 0.75f;
      l.ambient = 0.40f;
      break;
    case env::Kind::kPlain:
      l.zenith = rgb(64, 118, 215);
      l.horizon = rgb(196, 214, 236);
      l.fog_m = 260.0f;
      l.sun = V3(-0.30f, 0.45f, -0.65f).normalized();
      l.sun_gain = 0.70f;
      l.ambient = 0.42f;
      break;
  }
  l.range_m = 4.0f * l.fog_m;
  return l;
}

const Look kLooks[env::kKindCount] = {make_look(env::Kind::kForest), make_look(env::Kind::kMountain),
                                      make_look(env::Kind::kPlain), make_look(env::Kind::kHillForest),
                                      make_look(env::Kind::kUnderstorey)};

inline float hash2(int32_t x, int32_t y) {
  uint32_t h = static_cast<uint32_t>(x) * 0x8DA6B343u ^ static_cast<uint32_t>(y) * 0xD8163841u;
  h ^= h >> 13;
  h *= 0x5BD1E995u;
  h ^= h >> 15;
  return static_cast<float>(h & 0xFFFFFFu) * (1.0f / 16777216.0f);
}

// Smooth value noise in [0, 1), lattice spacing 1.
inline float vnoise(float x, float y) {
  const float fx = std::floor(x), fy = std::floor(y);
  const auto ix = static_cast<int32_t>(fx), iy = static_cast<int32_t>(fy);
  const float tx = x - fx, ty = y - fy;
  const float sx = tx * tx * (3 - 2 * tx), sy = ty * ty * (3 - 2 * ty);
  const float a = hash2(ix, iy), b = hash2(ix + 1, iy), c = hash2(ix, iy + 1), d = hash2(ix + 1, iy + 1);
  const float ab = a + (b - a) * sx, cd = c + (d - c) * sx;
  return ab + (cd - ab) * sy;
}

inline float fbm2(float x, float y) { return 0.65f * vnoise(x, y) + 0.35f * vnoise(2.3f * x + 17.0f, 2.3f * y - 5.0f); }

inline V3 mix(const V3& a, const V3& b, float t) { return a + (b - a) * t; }

V3 sky(const Look& l, const V3& d) {
  const float up = std::clamp(-d.z(), 0.0f, 1.0f);
  V3 c = mix(l.horizon, l.zenith, std::sqrt(up));
  const float s = std::max(0.0f, d.dot(l.sun));
  const float s2 = s * s, s4 = s2 * s2, s16 = s4 * s4 * s4 * s4;
  return c + V3(1.0f, 0.95f, 0.8f) * (0.45f * s16 * s16);
}

// Surface colour (albedo) with its procedural texture, before lighting.
V3 albedo(const Look& l, env::Kind kind, const env::Hit& h, const env::Environment& w) {
  const V3& p = h.point;
  const V3& base = l.material[static_cast<int>(h.material)];
  switch (h.material) {
    case Material::kBark: {
      const auto& prim = w.primitives()[static_cast<std::size_t>(h.primitive)];
      const float ang = std::atan2(p.y() - prim.a.y(), p.x() - prim.a.x());
      const float k = static_cast<float>(h.primitive & 63);
      const float wobble = vnoise(p.z() * 0.9f, k * 3.7f);
      const float stripes = 0.5f + 0.5f * std::sin(ang * 9.0f + 5.0f * wobble + k);
      const float grain = vnoise(ang * 6.0f + k, p.z() * 4.0f);
      return base * (0.62f + 0.30f * stripes + 0.22f * grain);
    }
    case Material::kFoliage: {
      const float n = fbm2(1.4f * (p.x() + 0.6f * p.z()), 1.4f * (p.y() - 0.5f * p.z()));
      return base * (0.55f + 0.8f * n);
    }
    case Material::kBush: {
      const float n = fbm2(3.0f * (p.x() + p.z()), 3.0f * (p.y() - p.z()));
      return base * (0.6f + 0.7f * n);
    }
    case Material::kPine: {
      const float n = fbm2(2.5f * (p.x() + p.z()), 2.5f * (p.y() + 0.7f * p.z()));
      V3 c = base * (0.6f + 0.7f * n);
      if (kind == env::Kind::kMountain && h.normal.z() < -0.45f && n > 0.45f) c = mix(c, l.material[static_cast<int>(Material::kSnow)], 0.8f);
      return c;
    }
    case Material::kRock: {
      const float n = fbm2(1.8f * (p.x() + p.z()), 1.8f * (p.y() - p.z()));
      V3 c = base * (0.7f + 0.5f * n);
      if (kind == env::Kind::kMountain && h.normal.z() < -0.6f) c = mix(c, l.material[static_cast<int>(Material::kSnow)], 0.85f);
      return c;
    }
    case Material::kMetal:
      return base;
    case Material::kWood: {
      const float n = vnoise(4.0f * (p.x() + p.y()), 6.0f * p.z());
      return base * (0.75f + 0.4f * n);
    }
    case Material::kLitter: {
      const float coarse = vnoise(0.35f * p.x(), 0.35f * p.y());
      const float fine = fbm2(2.2f * p.x(), 2.2f * p.y());
      const V3 moss = rgb(70, 96, 40);
      V3 c = mix(base, moss, std::clamp(2.0f * coarse - 0.6f, 0.0f, 1.0f)) * (0.6f + 0.6f * fine);
      // Sun flecks through the canopy.
      const float fleck = vnoise(0.6f * p.x() + 31.0f, 0.6f * p.y());
      return c * (0.75f + 0.6f * fleck * fleck);
    }
    case Material::kGrass: {
      const float coarse = vnoise(0.08f * p.x(), 0.08f * p.y());
      const float fine = fbm2(1.7f * p.x(), 1.7f * p.y());
      return mix(base, rgb(120, 150, 60), 0.6f * coarse) * (0.7f + 0.45f * fine);
    }
    case Material::kSnow: {
      const float n = fbm2(0.45f * p.x() + 0.2f * p.y(), 1.1f * p.y());
      return base * (0.86f + 0.14f * n);
    }
    case Material::kStone: {
      const float n = fbm2(0.9f * p.x(), 0.9f * p.y() + 0.5f * p.z());
      return base * (0.7f + 0.5f * n);
    }
  }
  return base;
}

inline uint8_t to_byte(float v) {
  return static_cast<uint8_t>(std::clamp(v * 255.0f + 0.5f, 0.0f, 255.0f));
}


constexpr float kRayEps = 1e-4f;

float gap_at(const env::Environment& w, const V3& o, const V3& d, float t) {
  const V3 p = o + t * d;
  return -p.z() - static_cast<float>(w.ground_height(p.x(), p.y()));
}

// Brute force: every primitive, then the ground by fixed steps (5 cm near, growing with
// distance: 0.25 % of t) and 40 bisections.
bool brute_raycast(const env::Environment& w, const std::vector<int>& cand, const V3& o, const V3& d, float t_max,
                   env::Hit& hit) {
  float best = t_max;
  int best_k = -1;
  V3 best_n(0, 0, -1);
  for (int k : cand) {
    float t;
    V3 nrm;
    if (env::intersect(w.primitives()[static_cast<std::size_t>(k)], o, d, kRayEps, best, t, nrm)) {
      best = t;
      best_k = k;
      best_n = nrm;
    }
  }
  bool ground = false;
  float tg = 0;
  if (gap_at(w, o, d, 0) > 0) {
    float t_prev = 0;
    for (float t = 0.05f;; t += std::max(0.05f, 0.0025f * t)) {
      const float tt = std::min(t, best);
      if (gap_at(w, o, d, tt) <= 0) {
        float lo = t_prev, hi = tt;
        for (int i = 0; i < 40; ++i) {
          const float mid = 0.5f * (lo + hi);
          if (gap_at(w, o, d, mid) > 0) lo = mid; else hi = mid;
        }
        tg = hi;
        ground = tg > 0 && tg <= best;
        break;
      }
      t_prev = tt;
      if (tt >= best) break;
    }
  }
  if (ground) {
    hit.t = tg;
    hit.point = o + tg * d;
    hit.primitive = -1;
    const float e = 0.25f * static_cast<float>(w.height_field_step_m());
    const float x = hit.point.x(), y = hit.point.y();
    const float gx = static_cast<float>(w.ground_height(x + e, y) - w.ground_height(x - e, y)) / (2 * e);
    const float gy = static_cast<float>(w.ground_height(x, y + e) - w.ground_height(x, y - e)) / (2 * e);
    hit.normal = V3(-gx, -gy, -1).normalized();
    hit.material = w.ground_material(x, y);
    return true;
  }
  if (best_k < 0) return false;
  hit.t = best;
  hit.point = o + best * d;
  hit.normal = best_n;
  hit.primitive = best_k;
  hit.material = w.primitives()[static_cast<std::size_t>(best_k)].material;
  return true;
}

// The first renderer's per-pixel loop, with the brute-force cast.
std::vector<uint8_t> render(const CameraConfig& cfg, const env::Environment& world, const Eigen::Vector3d& p_ned,
                            const Eigen::Quaterniond& q) {
  const double f = 0.5 * cfg.width / std::tan(0.5 * cfg.hfov_deg * kDegToRad);
  const Eigen::Matrix3d tilt = Eigen::AngleAxisd(cfg.pitch_deg * kDegToRad, Eigen::Vector3d::UnitY()).toRotationMatrix();
  const Look& l = kLooks[static_cast<int>(world.kind())];
  const env::Kind kind = world.kind();
  const Eigen::Matrix3f r = q.normalized().toRotationMatrix().cast<float>();
  const V3 o = p_ned.cast<float>();
  // Primitives whose bounding sphere reaches within range of the camera (exact cull).
  std::vector<int> cand;
  for (std::size_t k = 0; k < world.primitives().size(); ++k) {
    const env::Primitive& p = world.primitives()[k];
    const V3 c(p.bound_n, p.bound_e, 0.5f * (p.top_z + p.bottom_z));
    const float rad = std::hypot(p.bound_r, 0.5f * (p.bottom_z - p.top_z));
    if ((c - o).norm() - rad <= l.range_m) cand.push_back(static_cast<int>(k));
  }
  const float inv_fog = 1.0f / l.fog_m;
  std::vector<uint8_t> img(static_cast<std::size_t>(cfg.width) * static_cast<std::size_t>(cfg.height) * 3u);
  uint8_t* out = img.data();
  for (int v = 0; v < cfg.height; ++v) {
    for (int u = 0; u < cfg.width; ++u) {
      const Eigen::Vector3d cam(1.0, (u + 0.5 - 0.5 * cfg.width) / f, (v + 0.5 - 0.5 * cfg.height) / f);
      const V3 ray = (tilt * cam.normalized()).cast<float>();
      const V3 d = r * ray;
      env::Hit h;
      V3 c;
      if (brute_raycast(world, cand, o, d, l.range_m, h)) {
        const V3 a = albedo(l, kind, h, world);
        float lambert = std::max(0.0f, h.normal.dot(l.sun));
        if (h.material == Material::kFoliage || h.material == Material::kBush || h.material == Material::kPine) {
          lambert = 0.5f * lambert + 0.25f;
        }
        float shade = l.ambient + l.sun_gain * lambert;
        if (h.material != Material::kFoliage) shade *= l.canopy_shade;
        c = a * shade;
        const float fog = std::exp(-h.t * inv_fog);
        c = mix(l.horizon, c, fog);
      } else {
        c = sky(l, d);
      }
      out[0] = to_byte(c.z());
      out[1] = to_byte(c.y());
      out[2] = to_byte(c.x());
      out += 3;
    }
  }
  return img;
}

}  // namespace ref

struct Diff {
  double mean = 0;       // mean absolute difference per channel, grey levels
  double frac_big = 0;   // fraction of pixels whose largest channel difference exceeds kBig
  int max = 0;
};
constexpr int kBigLevels = 12;

Diff compare(const std::vector<uint8_t>& a, const std::vector<uint8_t>& b) {
  Diff d;
  long sum = 0, big = 0;
  for (std::size_t i = 0; i < a.size(); i += 3) {
    int m = 0;
    for (std::size_t c = 0; c < 3; ++c) {
      const int x = std::abs(static_cast<int>(a[i + c]) - static_cast<int>(b[i + c]));
      sum += x;
      m = std::max(m, x);
    }
    d.max = std::max(d.max, m);
    if (m > kBigLevels) ++big;
  }
  d.mean = static_cast<double>(sum) / static_cast<double>(a.size());
  d.frac_big = static_cast<double>(big) / static_cast<double>(a.size() / 3);
  return d;
}

struct View {
  double n, e, agl, yaw_deg, pitch_deg, roll_deg;
};

Eigen::Quaterniond attitude(const View& v) {
  constexpr double k = 3.14159265358979323846 / 180.0;
  return Eigen::Quaterniond(Eigen::AngleAxisd(v.yaw_deg * k, Eigen::Vector3d::UnitZ()) *
                            Eigen::AngleAxisd(v.pitch_deg * k, Eigen::Vector3d::UnitY()) *
                            Eigen::AngleAxisd(v.roll_deg * k, Eigen::Vector3d::UnitX()));
}

// The brute-force reference costs ~100x the renderer: unoptimised (Debug / sanitizer) builds
// compare one view per call at half resolution, which keeps the test within seconds there.
#ifdef NDEBUG
constexpr bool kReduced = false;
#else
constexpr bool kReduced = true;
#endif

void expect_matches_reference(env::Kind kind, uint64_t seed, CameraConfig cfg, std::vector<View> views) {
  const env::Environment w = env::Environment::generate(kind, seed);
  if (kReduced) {
    cfg.width = std::max(8, cfg.width / 2);
    cfg.height = std::max(8, cfg.height / 2);
    views.resize(1);
  }
  const Camera cam(cfg);
  for (const View& v : views) {
    const Eigen::Vector3d p(v.n, v.e, -(w.ground_height(v.n, v.e) + v.agl));
    std::vector<uint8_t> fast(cam.frame_bytes());
    ASSERT_TRUE(cam.render(w, p, attitude(v), fast));
    const std::vector<uint8_t> slow = ref::render(cfg, w, p, attitude(v));
    const Diff d = compare(fast, slow);
    std::printf("%-8s seed %llu %dx%d view (%.0f, %.0f, agl %.1f, yaw %.0f, pitch %.0f, roll %.0f): mean %.3f, "
                ">%d levels %.2f %% of pixels, max %d\n",
                env::kind_name(kind), static_cast<unsigned long long>(seed), cfg.width, cfg.height, v.n, v.e, v.agl,
                v.yaw_deg, v.pitch_deg, v.roll_deg, d.mean, kBigLevels, 100.0 * d.frac_big, d.max);
    // Bounds: the first renderer itself scored at most mean 0.14 and 0.29 % here (its ground
    // march stopped a few mm short and could miss grazing ridges); a 3 % brightness change of
    // the forest floor alone scores mean 0.3-0.7.
    EXPECT_LT(d.mean, 0.15) << env::kind_name(kind) << " mean difference above noise level";
    EXPECT_LT(d.frac_big, 0.005) << env::kind_name(kind) << " too many pixels differ by more than " << kBigLevels;
  }
}

const std::vector<View> kViews = {
    {0, 0, 2.0, 30, 0, 0},     // level, the usual flying height
    {8, -5, 1.2, 140, -12, 8}, // nose down, rolled: more ground
    {-6, 9, 3.5, 250, 10, -6}, // nose up: canopy / sky
};

TEST(CameraReference, ForestMatchesTheFrozenBruteForceRenderer) {
  expect_matches_reference(env::Kind::kForest, 1, CameraConfig{64, 64, 90, 0}, kViews);
  expect_matches_reference(env::Kind::kForest, 5, CameraConfig{64, 48, 100, 8}, {kViews[1]});
}

TEST(CameraReference, HillForestMatchesTheFrozenBruteForceRenderer) {
  // Trunks standing on slopes: ground and obstacles both in most rays.
  expect_matches_reference(env::Kind::kHillForest, 2, CameraConfig{64, 64, 90, 0}, kViews);
}

TEST(CameraReference, MountainMatchesTheFrozenBruteForceRenderer) {
  expect_matches_reference(env::Kind::kMountain, 1, CameraConfig{64, 64, 90, 0}, kViews);
  expect_matches_reference(env::Kind::kMountain, 4, CameraConfig{64, 48, 100, 8}, {kViews[1]});
}

TEST(CameraReference, PlainMatchesTheFrozenBruteForceRenderer) {
  expect_matches_reference(env::Kind::kPlain, 1, CameraConfig{64, 64, 90, 0}, kViews);
  expect_matches_reference(env::Kind::kPlain, 2, CameraConfig{64, 48, 100, 8}, {kViews[2]});
}

}  // namespace
}  // namespace canopy::sitl::camera
