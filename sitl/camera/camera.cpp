// Software ray-casting camera (see camera.hpp).
#include "sitl/camera/camera.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>

namespace canopy::sitl::camera {

namespace {

using V3 = Eigen::Vector3f;
using env::Material;

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;
constexpr int kMaxSide = 4096;
// Coherent-ray tiles: pixel columns and rows per tile (narrower tiles, 1-4 x 8-16, were tried:
// no faster for the 64x64 forest view, the lists are short already).
constexpr int kTileU = 8;
constexpr int kTileV = 8;
// Rays ending within this distance and staying above the highest terrain around the camera
// cannot meet the ground (the ground cast is skipped for them).
constexpr float kNearRadiusM = 40.0f;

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

// floor() as an integer without the library call (equal to std::floor for |x| < 2^31).
inline int32_t ifloor(float x) {
  const auto i = static_cast<int32_t>(x);
  return i - (x < static_cast<float>(i) ? 1 : 0);
}

// Smooth value noise in [0, 1), lattice spacing 1.
[[gnu::always_inline]] inline float vnoise(float x, float y) {
  const int32_t ix = ifloor(x), iy = ifloor(y);
  const float fx = static_cast<float>(ix), fy = static_cast<float>(iy);
  const float tx = x - fx, ty = y - fy;
  const float sx = tx * tx * (3 - 2 * tx), sy = ty * ty * (3 - 2 * ty);
  const float a = hash2(ix, iy), b = hash2(ix + 1, iy), c = hash2(ix, iy + 1), d = hash2(ix + 1, iy + 1);
  const float ab = a + (b - a) * sx, cd = c + (d - c) * sx;
  return ab + (cd - ab) * sy;
}

inline float fbm2(float x, float y) { return 0.65f * vnoise(x, y) + 0.35f * vnoise(2.3f * x + 17.0f, 2.3f * y - 5.0f); }

inline V3 mix(const V3& a, const V3& b, float t) { return a + (b - a) * t; }

// atan2 by octant reduction and a minimax polynomial (error below 1e-5 rad, a few hundredths
// of a grey level in the bark stripes), about ten times cheaper than the library call.
inline float fast_atan2(float y, float x) {
  constexpr float kHalfPi = 1.57079632679f, kPi = 3.14159265359f;
  const float ax = std::fabs(x), ay = std::fabs(y);
  const float hi = std::max(ax, ay);
  if (hi == 0.0f) return 0.0f;
  const float a = std::min(ax, ay) / hi, s = a * a;
  float r = ((((0.0208351f * s - 0.0851330f) * s + 0.1801410f) * s - 0.3302995f) * s + 0.9998660f) * a;
  if (ay > ax) r = kHalfPi - r;
  if (x < 0) r = kPi - r;
  return y < 0 ? -r : r;
}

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
      const float ang = fast_atan2(p.y() - prim.a.y(), p.x() - prim.a.x());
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

}  // namespace

std::optional<std::string> validate(const CameraConfig& c) {
  char buf[128];
  if (c.width < 1 || c.width > kMaxSide) {
    std::snprintf(buf, sizeof buf, "camera width %d out of range 1..%d", c.width, kMaxSide);
    return std::string(buf);
  }
  if (c.height < 1 || c.height > kMaxSide) {
    std::snprintf(buf, sizeof buf, "camera height %d out of range 1..%d", c.height, kMaxSide);
    return std::string(buf);
  }
  if (!(c.hfov_deg > 0.0 && c.hfov_deg <= 170.0)) {
    std::snprintf(buf, sizeof buf, "camera hfov_deg %g out of range (0, 170]", c.hfov_deg);
    return std::string(buf);
  }
  if (!(c.pitch_deg >= -90.0 && c.pitch_deg <= 90.0)) {
    std::snprintf(buf, sizeof buf, "camera pitch_deg %g out of range [-90, 90]", c.pitch_deg);
    return std::string(buf);
  }
  return std::nullopt;
}

Camera::Camera(const CameraConfig& config) : config_(config) {
  if (auto err = validate(config)) throw std::invalid_argument(*err);
  const double f = 0.5 * config.width / std::tan(0.5 * config.hfov_deg * kDegToRad);
  const double pitch = config.pitch_deg * kDegToRad;
  // Camera frame = body FRD pitched about +Y (positive pitch raises +X towards -Z).
  const Eigen::Matrix3d tilt = Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()).toRotationMatrix();
  rays_body_.resize(static_cast<std::size_t>(config.width) * static_cast<std::size_t>(config.height));
  for (int v = 0; v < config.height; ++v) {
    for (int u = 0; u < config.width; ++u) {
      const Eigen::Vector3d cam(1.0, (u + 0.5 - 0.5 * config.width) / f, (v + 0.5 - 0.5 * config.height) / f);
      rays_body_[static_cast<std::size_t>(v * config.width + u)] = (tilt * cam.normalized()).cast<float>();
    }
  }
  // Strip planes: through the centre and a pixel-edge column (row) line.
  tiles_u_ = (config.width + kTileU - 1) / kTileU;
  tiles_v_ = (config.height + kTileV - 1) / kTileV;
  for (int k = 0; k <= tiles_u_; ++k) {
    const double y = (std::min(k * kTileU, config.width) - 0.5 * config.width) / f;
    col_planes_.push_back((tilt * Eigen::Vector3d(-y, 1.0, 0.0).normalized()).cast<float>());
  }
  for (int k = 0; k <= tiles_v_; ++k) {
    const double z = (std::min(k * kTileV, config.height) - 0.5 * config.height) / f;
    row_planes_.push_back((tilt * Eigen::Vector3d(-z, 0.0, 1.0).normalized()).cast<float>());
  }
}

namespace {

// A primitive as the per-frame lists see it: a capsule (segment a-b, radius r, relative to the
// camera centre) containing it, its distance from the camera, and its horizontal bounding circle
// (relative too) for the per-ray pre-test.
struct Cand {
  V3 a, b;
  float r;
  float near_m;      // lower bound of the distance to any point of the primitive
  float cn, ce, cr;  // bounding circle
  float tz, bz;      // depth range (top, bottom)
  uint32_t prim;
};

// Strip planes of one direction as separate coordinate arrays, so that the per-candidate dot
// products over all planes run as one vectorisable loop.
struct PlaneSet {
  std::vector<float> x, y, z;
  static constexpr std::size_t kLanes = 4;   // arrays padded to a multiple (zero normals)
  std::size_t count = 0;                      // real planes
  void assign(const std::vector<V3>& planes) {
    count = planes.size();
    const std::size_t padded = (count + kLanes - 1) / kLanes * kLanes;
    x.assign(padded, 0.0f);
    y.assign(padded, 0.0f);
    z.assign(padded, 0.0f);
    for (std::size_t k = 0; k < count; ++k) {
      x[k] = planes[k].x();
      y[k] = planes[k].y();
      z[k] = planes[k].z();
    }
  }
};
struct Scratch {
  std::vector<Cand> cands;                      // in range, nearest first
  std::vector<Cand> sorted;                     // sort buffer
  std::vector<uint64_t> keys;                   // sort keys (distance bits, index)
  std::vector<int> c0, c1, r0, r1;              // per candidate: tile columns/rows touched
  std::vector<uint32_t> tile_idx, tile_start;   // per-tile lists (CSR), nearest first
  std::vector<uint32_t> fill;
  std::vector<V3> cols, rows;                   // strip planes in the world frame
  PlaneSet col_set, row_set;                    // the same, one array per coordinate
};

// Capsule containing primitive p (every shape lies within its radius of the segment).
void bounding_capsule(const env::Primitive& p, V3& a, V3& b, float& r) {
  switch (p.shape) {
    case env::Shape::kCylinder:
    case env::Shape::kCone:
    case env::Shape::kCapsule:
      a = p.a;
      b = p.b;
      r = p.radius;
      return;
    case env::Shape::kEllipsoid:
      a = b = p.a;
      r = p.radius * std::max(1.0f, p.squash);
      return;
  }
  a = b = p.a;
  r = p.radius;
}

float segment_distance(const V3& a, const V3& b) {   // from the origin
  const V3 ab = b - a;
  const float l2 = ab.squaredNorm();
  const float s = l2 > 0 ? std::clamp(-a.dot(ab) / l2, 0.0f, 1.0f) : 0.0f;
  return (a + s * ab).norm();
}

// Which side of a plane through the camera centre (unit normal n) the capsule lies on:
// -1 entirely negative, +1 entirely positive, 0 both (margins for rounding).
inline int side(const V3& n, const Cand& c) {
  constexpr float margin = 2e-3f;   // m; rounding in these dot products is ~1e-5 m at 400 m
  const float da = n.dot(c.a), db = n.dot(c.b);
  if (std::max(da, db) + c.r < -margin) return -1;
  if (std::min(da, db) - c.r > margin) return 1;
  return 0;
}

constexpr int kMaxPlanes = kMaxSide + 4;   // a strip per pixel at most, padded to 4 lanes

// Range [k0, k1] of strips between consecutive planes the capsule may touch (strip k lies on
// the positive side of plane k and the negative side of plane k + 1); k0 > k1 when none.
// Same decisions as side() plane by plane (the dot products are the same expressions).
void strips(const PlaneSet& planes, const Cand& c, int& k0, int& k1) {
  constexpr float margin = 2e-3f;   // as side()
  const int n = static_cast<int>(planes.count) - 1;
  float lo[kMaxPlanes], hi[kMaxPlanes];
  const float* px = planes.x.data();
  const float* py = planes.y.data();
  const float* pz = planes.z.data();
  const float ax = c.a.x(), ay = c.a.y(), az = c.a.z(), bx = c.b.x(), by = c.b.y(), bz = c.b.z();
  constexpr std::size_t kL = PlaneSet::kLanes;
  for (std::size_t k0l = 0; k0l < planes.x.size(); k0l += kL) {
    for (std::size_t j = 0; j < kL; ++j) {   // fixed width: the compiler vectorises it
      const std::size_t k = k0l + j;
      const float da = px[k] * ax + py[k] * ay + pz[k] * az;
      const float db = px[k] * bx + py[k] * by + pz[k] * bz;
      lo[k] = std::min(da, db) - c.r;
      hi[k] = std::max(da, db) + c.r;
    }
  }
  k0 = n;
  k1 = -1;
  for (int k = 0; k < n; ++k) {
    // side(plane k) != -1 and side(plane k + 1) != +1.
    const bool touched = !(hi[k] < -margin) && !(lo[k + 1] > margin);
    k0 = touched && k < k0 ? k : k0;
    k1 = touched ? k : k1;
  }
}

constexpr float kRayEps = 1e-4f;   // smallest t accepted for an obstacle hit (as the world's ray cast)

// Nearest obstacle along o + t d, 0 < t <= t_max, among the tile's candidates (nearest first).
bool cast_obstacles(const env::Environment& w, const Scratch& s, const uint32_t* begin, const uint32_t* end,
                    const V3& o, const V3& d, float t_max, env::Hit& hit) {
  const float dh2 = d.x() * d.x() + d.y() * d.y();
  float best = t_max;
  int best_k = -1;
  V3 best_n(0, 0, -1);
  const auto& prims = w.primitives();
  for (const uint32_t* it = begin; it != end; ++it) {
    const Cand& c = s.cands[*it];
    if (c.near_m >= best) break;   // this and every later candidate lie beyond the best hit
    const float cross = c.cn * d.y() - c.ce * d.x();
    if (cross * cross > c.cr * c.cr * dh2) continue;   // the horizontal line misses the circle
    // Depth the ray spans between the candidate's distance and the best hit so far.
    const float z0 = d.z() * c.near_m, z1 = d.z() * best;
    if (c.bz < std::min(z0, z1) || c.tz > std::max(z0, z1)) continue;
    float t;
    V3 nrm;
    if (env::intersect(prims[c.prim], o, d, kRayEps, best, t, nrm)) {
      best = t;
      best_k = static_cast<int>(c.prim);
      best_n = nrm;
    }
  }
  if (best_k < 0) return false;
  hit.t = best;
  hit.point = o + best * d;
  hit.normal = best_n;
  hit.primitive = best_k;
  hit.material = prims[static_cast<std::size_t>(best_k)].material;
  return true;
}

}  // namespace

struct FramePlan::Impl {
  const env::Environment* world = nullptr;
  Eigen::Matrix3f r;
  V3 o;
  float near_top = 0, cam_alt = 0, ground_min = 0;
  Scratch s;
};

FramePlan::FramePlan() : impl_(std::make_unique<Impl>()) {}
FramePlan::~FramePlan() = default;

void Camera::plan(const env::Environment& world, const Eigen::Vector3d& p_ned, const Eigen::Quaterniond& q,
                  FramePlan& plan) const {
  FramePlan::Impl& fp = *plan.impl_;
  const Look& l = kLooks[static_cast<int>(world.kind())];
  fp.world = &world;
  fp.r = q.normalized().toRotationMatrix().cast<float>();
  fp.o = p_ned.cast<float>();
  const Eigen::Matrix3f& r = fp.r;
  const V3& o = fp.o;
  const float range = l.range_m;

  // Per-frame candidate lists: primitives within range, binned into the tiles whose column
  // and row strips they touch; every list is nearest first.
  Scratch& s = fp.s;
  s.cols.resize(col_planes_.size());
  s.rows.resize(row_planes_.size());
  for (std::size_t k = 0; k < col_planes_.size(); ++k) s.cols[k] = r * col_planes_[k];
  for (std::size_t k = 0; k < row_planes_.size(); ++k) s.rows[k] = r * row_planes_[k];
  s.col_set.assign(s.cols);
  s.row_set.assign(s.rows);
  s.cands.clear();
  const auto& prims = world.primitives();
  for (std::size_t k = 0; k < prims.size(); ++k) {
    Cand c;
    bounding_capsule(prims[k], c.a, c.b, c.r);
    c.a -= o;
    c.b -= o;
    // Outside the frame's first or last column plane, or its first or last row plane.
    if (side(s.cols.front(), c) == -1 || side(s.cols.back(), c) == 1) continue;
    if (side(s.rows.front(), c) == -1 || side(s.rows.back(), c) == 1) continue;
    c.near_m = std::max(0.0f, segment_distance(c.a, c.b) - c.r);
    if (c.near_m > range) continue;
    c.cn = prims[k].bound_n - o.x();
    c.ce = prims[k].bound_e - o.y();
    c.cr = prims[k].bound_r * 1.001f + 1e-3f;
    c.tz = prims[k].top_z - o.z() - 1e-3f;
    c.bz = prims[k].bottom_z - o.z() + 1e-3f;
    c.prim = static_cast<uint32_t>(k);
    s.cands.push_back(c);
  }
  // Nearest first, ties by primitive index: near_m >= +0, so its bits order like its value, and
  // one 64-bit key (bits << 32 | index into cands, which are in primitive order) sorts by both.
  s.keys.resize(s.cands.size());
  for (std::size_t i = 0; i < s.cands.size(); ++i) {
    uint32_t bits;
    std::memcpy(&bits, &s.cands[i].near_m, sizeof bits);
    s.keys[i] = (uint64_t{bits} << 32) | i;
  }
  std::sort(s.keys.begin(), s.keys.end());
  s.sorted.resize(s.cands.size());
  for (std::size_t i = 0; i < s.keys.size(); ++i) s.sorted[i] = s.cands[static_cast<uint32_t>(s.keys[i])];
  std::swap(s.cands, s.sorted);
  const std::size_t n_tiles = static_cast<std::size_t>(tiles_u_) * static_cast<std::size_t>(tiles_v_);
  const std::size_t n_cands = s.cands.size();
  s.c0.resize(n_cands); s.c1.resize(n_cands); s.r0.resize(n_cands); s.r1.resize(n_cands);
  s.tile_start.assign(n_tiles + 1, 0);
  for (std::size_t i = 0; i < n_cands; ++i) {
    strips(s.col_set, s.cands[i], s.c0[i], s.c1[i]);
    if (s.c0[i] > s.c1[i]) continue;
    strips(s.row_set, s.cands[i], s.r0[i], s.r1[i]);
    for (int tv = s.r0[i]; tv <= s.r1[i]; ++tv)
      for (int tu = s.c0[i]; tu <= s.c1[i]; ++tu) ++s.tile_start[static_cast<std::size_t>(tv * tiles_u_ + tu) + 1];
  }
  for (std::size_t t = 0; t < n_tiles; ++t) s.tile_start[t + 1] += s.tile_start[t];
  s.tile_idx.resize(s.tile_start[n_tiles]);
  s.fill.assign(s.tile_start.begin(), s.tile_start.end() - 1);
  for (std::size_t i = 0; i < n_cands; ++i) {
    if (s.c0[i] > s.c1[i]) continue;
    for (int tv = s.r0[i]; tv <= s.r1[i]; ++tv)
      for (int tu = s.c0[i]; tu <= s.c1[i]; ++tu) s.tile_idx[s.fill[static_cast<std::size_t>(tv * tiles_u_ + tu)]++] = static_cast<uint32_t>(i);
  }

  // Highest terrain near the camera: rays ending within kNearRadiusM and staying above it
  // cannot meet the ground.
  fp.near_top = static_cast<float>(world.max_ground_height(p_ned.x(), p_ned.y(), kNearRadiusM));
  fp.cam_alt = -o.z();
  fp.ground_min = static_cast<float>(world.min_ground_height());
}

bool Camera::shade_tiles(const FramePlan& plan, int begin, int end, std::span<uint8_t> bgr) const {
  if (bgr.size() < frame_bytes()) return false;
  const FramePlan::Impl& fp = *plan.impl_;
  const env::Environment& world = *fp.world;
  const Look& l = kLooks[static_cast<int>(world.kind())];
  const env::Kind kind = world.kind();
  const Eigen::Matrix3f& r = fp.r;
  const V3& o = fp.o;
  const Scratch& s = fp.s;
  const float inv_fog = 1.0f / l.fog_m;
  const float range = l.range_m;
  const float near_radius = kNearRadiusM;
  const float near_top = fp.near_top, cam_alt = fp.cam_alt, ground_min = fp.ground_min;
  uint8_t* out = bgr.data();
  begin = std::max(begin, 0);
  end = std::min(end, tile_count());
  for (int ti = begin; ti < end; ++ti) {
    const int tv = ti / tiles_u_, tu = ti % tiles_u_;
    const uint32_t* lb = s.tile_idx.data() + s.tile_start[static_cast<std::size_t>(ti)];
    const uint32_t* le = s.tile_idx.data() + s.tile_start[static_cast<std::size_t>(ti) + 1];
    const int v_end = std::min((tv + 1) * kTileV, config_.height), u_end = std::min((tu + 1) * kTileU, config_.width);
    for (int v = tv * kTileV; v < v_end; ++v) {
      for (int u = tu * kTileU; u < u_end; ++u) {
        const std::size_t px = static_cast<std::size_t>(v) * static_cast<std::size_t>(config_.width) + static_cast<std::size_t>(u);
        const V3 d = r * rays_body_[px];
        env::Hit h;
        // Obstacles first (cheap with the tile lists); their hit bounds the ground cast, which is
        // skipped when the ray stays above every terrain point within its reach.
        // A descending ray is below the lowest terrain (so has met the ground) by t_low.
        const float t_low = d.z() > 1e-6f ? (cam_alt - ground_min) / d.z() + 1e-3f : range;
        const float t_lim = std::min(range, t_low);
        const bool obstacle = cast_obstacles(world, s, lb, le, o, d, t_lim, h);
        const float t_g = obstacle ? h.t : t_lim;
        bool got = obstacle;
        if (t_g > near_radius || std::min(cam_alt, cam_alt - d.z() * t_g) <= near_top) {
          got = world.raycast_ground(o, d, t_g, h) || obstacle;
        }
        V3 c;
        if (got) {
          const V3 a = albedo(l, kind, h, world);
          float lambert = std::max(0.0f, h.normal.dot(l.sun));
          if (h.material == Material::kFoliage || h.material == Material::kBush || h.material == Material::kPine) {
            lambert = 0.5f * lambert + 0.25f;   // light through leaves: softer terminator
          }
          // Under the canopy the ground and lower trunks get less sky light.
          float shade = l.ambient + l.sun_gain * lambert;
          if (h.material != Material::kFoliage) shade *= l.canopy_shade;
          c = a * shade;
          const float fog = std::exp(-h.t * inv_fog);
          c = mix(l.horizon, c, fog);
        } else {
          c = sky(l, d);
        }
        uint8_t* o3 = out + 3 * px;
        o3[0] = to_byte(c.z());
        o3[1] = to_byte(c.y());
        o3[2] = to_byte(c.x());
      }
    }
  }
  return true;
}

void Camera::copy_tile(int tile, std::span<const uint8_t> from, std::span<uint8_t> to) const {
  if (tile < 0 || tile >= tile_count() || from.size() < frame_bytes() || to.size() < frame_bytes()) return;
  const int tv = tile / tiles_u_, tu = tile % tiles_u_;
  const int u0 = tu * kTileU, u1 = std::min(u0 + kTileU, config_.width);
  const int v0 = tv * kTileV, v1 = std::min(v0 + kTileV, config_.height);
  const auto row_bytes = static_cast<std::size_t>(u1 - u0) * 3u;
  for (int v = v0; v < v1; ++v) {
    const std::size_t at = (static_cast<std::size_t>(v) * static_cast<std::size_t>(config_.width) + static_cast<std::size_t>(u0)) * 3u;
    std::copy_n(from.data() + at, row_bytes, to.data() + at);
  }
}

bool Camera::render(const env::Environment& world, const Eigen::Vector3d& p_ned, const Eigen::Quaterniond& q,
                    std::span<uint8_t> bgr) const {
  if (bgr.size() < frame_bytes()) return false;
  thread_local FramePlan fp;
  plan(world, p_ned, q, fp);
  return shade_tiles(fp, 0, tile_count(), bgr);
}

std::optional<std::string> write_ppm(const std::string& path, int width, int height, std::span<const uint8_t> bgr) {
  const std::size_t n = static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * 3u;
  if (width < 1 || height < 1 || bgr.size() < n) return "write_ppm: buffer smaller than " + std::to_string(width) + "x" + std::to_string(height) + "x3";
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) return "cannot open " + path + " for writing";
  std::fprintf(f, "P6\n%d %d\n255\n", width, height);
  std::vector<uint8_t> row(static_cast<std::size_t>(width) * 3u);
  bool ok = true;
  for (int y = 0; y < height && ok; ++y) {
    const uint8_t* src = bgr.data() + static_cast<std::size_t>(y) * row.size();
    for (std::size_t x = 0; x < row.size(); x += 3) {
      row[x] = src[x + 2];
      row[x + 1] = src[x + 1];
      row[x + 2] = src[x];
    }
    ok = std::fwrite(row.data(), 1, row.size(), f) == row.size();
  }
  ok = (std::fclose(f) == 0) && ok;
  if (!ok) return "write error on " + path;
  return std::nullopt;
}

}  // namespace canopy::sitl::camera
