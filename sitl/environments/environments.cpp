// Procedural environments (see environments.hpp).
#include "sitl/environments/environments.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <string>
#include <limits>

namespace canopy::sitl::env {

namespace {

using V3 = Eigen::Vector3f;

constexpr float kPi = 3.14159265358979f;
constexpr float kBig = 1e30f;
constexpr float kRayEps = 1e-4f;          // smallest t accepted for a hit, m

// splitmix64: a small, portable, well-mixed generator (std distributions differ by library).
struct Rng {
  uint64_t s;
  explicit Rng(uint64_t seed) : s(seed ^ 0x9E3779B97F4A7C15ull) {}
  uint64_t next() {
    uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
  float range(double lo, double hi) { return static_cast<float>(lo + (hi - lo) * uniform()); }
};

uint32_t hash3(uint64_t seed, int32_t x, int32_t y) {
  uint64_t h = seed * 0x9E3779B97F4A7C15ull;
  h ^= static_cast<uint64_t>(static_cast<uint32_t>(x)) * 0xC2B2AE3D27D4EB4Full;
  h ^= static_cast<uint64_t>(static_cast<uint32_t>(y)) * 0x165667B19E3779F9ull;
  h = (h ^ (h >> 29)) * 0xBF58476D1CE4E5B9ull;
  h ^= h >> 32;
  return static_cast<uint32_t>(h);
}

// Smooth value noise in [-1, 1] with lattice spacing 1.
double value_noise(uint64_t seed, double x, double y) {
  const double fx = std::floor(x), fy = std::floor(y);
  const auto ix = static_cast<int32_t>(fx), iy = static_cast<int32_t>(fy);
  const double tx = x - fx, ty = y - fy;
  const double sx = tx * tx * (3 - 2 * tx), sy = ty * ty * (3 - 2 * ty);
  auto v = [&](int32_t dx, int32_t dy) {
    return static_cast<double>(hash3(seed, ix + dx, iy + dy)) / 2147483647.5 - 1.0;
  };
  const double a = v(0, 0) + (v(1, 0) - v(0, 0)) * sx;
  const double b = v(0, 1) + (v(1, 1) - v(0, 1)) * sx;
  return a + (b - a) * sy;
}

// Sum of octaves: (wavelength m, amplitude m).
double fractal(uint64_t seed, double n, double e, std::initializer_list<std::pair<double, double>> octaves) {
  double h = 0;
  uint64_t k = 0;
  for (const auto& [wavelength, amplitude] : octaves) {
    h += amplitude * value_noise(seed + 7919 * (++k), n / wavelength, e / wavelength);
  }
  return h;
}

struct KindSetup {
  double fence_m;        // geofence half size
  double populate_m;     // obstacles are placed over this half size (beyond the fence too)
  double hf_step_m;      // height-field spacing
  double hf_half_m;      // height-field half size
  double grid_cell_m;    // obstacle grid cell
  double spawn_clear_m;  // no obstacle within this horizontal radius of the spawn point
  int obs_block_cells;   // obstacle grid cells per coarse block side (1: no coarse level)
};

constexpr KindSetup kSetup[] = {
    {50.0, 65.0, 1.0, 110.0, 4.0, 3.0, 1},      // forest
    {70.0, 95.0, 2.0, 220.0, 4.0, 4.0, 4},      // mountain
    {100.0, 220.0, 4.0, 300.0, 8.0, 15.0, 4},   // plain
    {50.0, 65.0, 1.0, 110.0, 4.0, 3.0, 1},      // hill forest (as the forest)
    {50.0, 65.0, 1.0, 110.0, 4.0, 3.0, 1},      // understorey (as the forest)
};
static_assert(std::size(kSetup) == kKindCount);

// Simple dart throwing with a hash grid of accepted discs (centre, radius).
class DiscSet {
 public:
  DiscSet(double half, double cell) : half_(half), cell_(cell), n_(static_cast<int>(std::ceil(2 * half / cell)) + 1) {
    cells_.resize(static_cast<std::size_t>(n_) * static_cast<std::size_t>(n_));
  }
  // True when a disc at (n, e) of radius r keeps `gap` from every accepted disc.
  bool free(double n, double e, double r, double gap, double max_r) const {
    const double reach = r + gap + max_r;
    const int i0 = idx(n - reach), i1 = idx(n + reach), j0 = idx(e - reach), j1 = idx(e + reach);
    for (int i = i0; i <= i1; ++i) {
      for (int j = j0; j <= j1; ++j) {
        for (int k : cells_[static_cast<std::size_t>(i * n_ + j)]) {
          const auto& d = discs_[static_cast<std::size_t>(k)];
          if (std::hypot(d[0] - n, d[1] - e) < d[2] + r + gap) return false;
        }
      }
    }
    return true;
  }
  void add(double n, double e, double r) {
    cells_[static_cast<std::size_t>(idx(n) * n_ + idx(e))].push_back(static_cast<int>(discs_.size()));
    discs_.push_back({n, e, r});
  }

 private:
  int idx(double x) const { return std::clamp(static_cast<int>(std::floor((x + half_) / cell_)), 0, n_ - 1); }
  double half_, cell_;
  int n_;
  std::vector<std::vector<int>> cells_;
  std::vector<std::array<double, 3>> discs_;
};

float sq(float x) { return x * x; }

// floor() as an integer without the library call (equal to std::floor for |x| < 2^31).
inline int ifloor(float x) {
  const auto i = static_cast<int>(x);
  return i - (x < static_cast<float>(i) ? 1 : 0);
}

}  // namespace

std::optional<Kind> parse_kind(std::string_view name) {
  if (name == "forest") return Kind::kForest;
  if (name == "mountain") return Kind::kMountain;
  if (name == "plain") return Kind::kPlain;
  if (name == "hill-forest") return Kind::kHillForest;
  if (name == "understorey") return Kind::kUnderstorey;
  return std::nullopt;
}

std::optional<Spec> parse_spec(std::string_view text, std::string* error) {
  auto fail = [&](const std::string& e) -> std::optional<Spec> {
    if (error != nullptr) *error = e;
    return std::nullopt;
  };
  const std::size_t at = text.find('@');
  const std::string_view name = text.substr(0, at);
  const std::optional<Kind> kind = parse_kind(name);
  if (!kind) return fail("'" + std::string(text) + "': expected " + kKindNames + " (optionally @DENSITY for a forest)");
  Spec s{*kind, 1.0};
  if (at == std::string_view::npos) return s;
  if (*kind != Kind::kForest && *kind != Kind::kHillForest && *kind != Kind::kUnderstorey)
    return fail("'" + std::string(text) + "': " + std::string(name) + " has no trunks to scale (@DENSITY is for the forests)");
  const std::string v(text.substr(at + 1));
  char* end = nullptr;
  s.density = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0' || !std::isfinite(s.density) || s.density < kMinDensityScale || s.density > kMaxDensityScale)
    return fail("'" + std::string(text) + "': density scale '" + v + "' is not a number in [" + std::to_string(kMinDensityScale).substr(0, 3) +
                ", " + std::to_string(kMaxDensityScale).substr(0, 3) + "]");
  return s;
}

const char* kind_name(Kind kind) {
  switch (kind) {
    case Kind::kForest: return "forest";
    case Kind::kMountain: return "mountain";
    case Kind::kPlain: return "plain";
    case Kind::kHillForest: return "hill-forest";
    case Kind::kUnderstorey: return "understorey";
  }
  return "?";
}

// ---------------------------------------------------------------------------------------------
// Shapes

// The shape tests, inlined into the grid walk (intersect() below is the public entry).
[[gnu::always_inline]] static inline bool intersect_shape(const Primitive& p, const V3& o, const V3& d, float t_min,
                                                         float t_max, float& t_out, V3& normal) {
  switch (p.shape) {
    case Shape::kCylinder: {
      const float ox = o.x() - p.a.x(), oy = o.y() - p.a.y();
      const float a = d.x() * d.x() + d.y() * d.y();
      const float b = ox * d.x() + oy * d.y();
      const float c = ox * ox + oy * oy - p.radius * p.radius;
      float best = t_max;
      bool found = false;
      if (a > 1e-12f) {
        const float disc = b * b - a * c;
        if (disc < 0) return false;
        const float t = (-b - std::sqrt(disc)) / a;
        if (t > t_min && t <= best) {
          const float z = o.z() + t * d.z();
          if (z >= p.a.z() && z <= p.b.z()) {
            best = t;
            found = true;
            normal = V3(ox + t * d.x(), oy + t * d.y(), 0).normalized();
          }
        }
      } else if (c > 0) {
        return false;
      }
      // Caps: top when coming from above, bottom when coming from below.
      if (std::fabs(d.z()) > 1e-12f) {
        const bool from_above = o.z() < p.a.z();
        const float zc = from_above ? p.a.z() : p.b.z();
        if (from_above == (d.z() > 0) && (from_above || o.z() > p.b.z())) {
          const float t = (zc - o.z()) / d.z();
          if (t > t_min && t <= best && sq(ox + t * d.x()) + sq(oy + t * d.y()) <= p.radius * p.radius) {
            best = t;
            found = true;
            normal = V3(0, 0, from_above ? -1.0f : 1.0f);
          }
        }
      }
      if (found) t_out = best;
      return found;
    }
    case Shape::kEllipsoid: {
      const float inv = 1.0f / p.squash;
      const V3 oc(o.x() - p.a.x(), o.y() - p.a.y(), (o.z() - p.a.z()) * inv);
      const V3 ds(d.x(), d.y(), d.z() * inv);
      const float a = ds.squaredNorm();
      const float b = oc.dot(ds);
      const float c = oc.squaredNorm() - p.radius * p.radius;
      const float disc = b * b - a * c;
      if (disc < 0) return false;
      const float t = (-b - std::sqrt(disc)) / a;
      if (t <= t_min || t > t_max) return false;
      t_out = t;
      const V3 q = o + t * d - p.a;
      normal = V3(q.x(), q.y(), q.z() * inv * inv).normalized();
      return true;
    }
    case Shape::kCone: {
      // Base centre a (depth a.z), apex b (depth b.z < a.z); radius grows linearly downwards.
      const float h = p.a.z() - p.b.z();
      const float k = p.radius / h, k2 = k * k;
      const float ox = o.x() - p.a.x(), oy = o.y() - p.a.y(), w0 = o.z() - p.b.z();
      const float A = d.x() * d.x() + d.y() * d.y() - k2 * d.z() * d.z();
      const float B = ox * d.x() + oy * d.y() - k2 * w0 * d.z();
      const float C = ox * ox + oy * oy - k2 * w0 * w0;
      float best = t_max;
      bool found = false;
      auto side = [&](float t) {
        if (t <= t_min || t > best) return;
        const float w = w0 + t * d.z();
        if (w < 0 || w > h) return;
        best = t;
        found = true;
        const float x = ox + t * d.x(), y = oy + t * d.y();
        normal = V3(x, y, -k2 * w).normalized();
      };
      if (std::fabs(A) > 1e-9f) {
        const float disc = B * B - A * C;
        if (disc >= 0) {
          const float s = std::sqrt(disc);
          const float t1 = (-B - s) / A, t2 = (-B + s) / A;
          side(std::min(t1, t2));
          side(std::max(t1, t2));
        }
      } else if (std::fabs(B) > 1e-12f) {
        side(-C / (2 * B));
      }
      if (o.z() > p.a.z() && d.z() < 0) {   // base disc seen from below
        const float t = (p.a.z() - o.z()) / d.z();
        if (t > t_min && t <= best && sq(ox + t * d.x()) + sq(oy + t * d.y()) <= p.radius * p.radius) {
          best = t;
          found = true;
          normal = V3(0, 0, 1);
        }
      }
      if (found) t_out = best;
      return found;
    }
    case Shape::kCapsule: {
      // Solve from the ray point nearest to the segment's start (shift s0): keeps the float
      // products small for distant rays (otherwise they cancel and the blade looks dotted).
      const float s0 = std::max(0.0f, (p.a - o).dot(d) - p.radius - (p.b - p.a).norm());
      const V3 o_far = o;
      const V3 o_near = o + s0 * d;
      const V3 ba = p.b - p.a, oa = o_near - p.a;
      const float baba = ba.dot(ba), bard = ba.dot(d), baoa = ba.dot(oa), rdoa = d.dot(oa),
                  oaoa = oa.dot(oa);
      const float r2 = p.radius * p.radius;
      float a = baba - bard * bard;
      float b = baba * rdoa - baoa * bard;
      float c = baba * oaoa - baoa * baoa - r2 * baba;
      float h = b * b - a * c;
      float t = -1;
      if (h >= 0 && a > 1e-12f) {
        t = (-b - std::sqrt(h)) / a;
        const float y = baoa + t * bard;
        if (!(y > 0 && y < baba)) {
          const V3 oc = (y <= 0) ? oa : V3(o_near - p.b);
          b = d.dot(oc);
          c = oc.dot(oc) - r2;
          h = b * b - c;
          t = h > 0 ? -b - std::sqrt(h) : -1;
        }
      } else {
        // Ray parallel to the axis (or missing the infinite cylinder): end spheres only.
        for (const V3* end : {&p.a, &p.b}) {
          const V3 oc = o_near - *end;
          const float bb = d.dot(oc), hh = bb * bb - (oc.dot(oc) - r2);
          if (hh > 0) {
            const float tt = -bb - std::sqrt(hh);
            if (tt + s0 > t_min && (t < 0 || tt < t)) t = tt;
          }
        }
      }
      if (t == -1.0f) return false;   // sentinel: no root found
      t += s0;
      if (t <= t_min || t > t_max) return false;
      t_out = t;
      const V3 q = o_far + t * d;
      const float s = std::clamp((q - p.a).dot(ba) / baba, 0.0f, 1.0f);
      normal = (q - (p.a + s * ba)).normalized();
      return true;
    }
  }
  return false;
}

bool intersect(const Primitive& p, const V3& o, const V3& d, float t_min, float t_max, float& t_out,
               V3& normal) {
  return intersect_shape(p, o, d, t_min, t_max, t_out, normal);
}

float distance(const Primitive& p, const V3& q) {
  switch (p.shape) {
    case Shape::kCylinder: {
      const float dr = std::hypot(q.x() - p.a.x(), q.y() - p.a.y()) - p.radius;
      const float dz = std::max(p.a.z() - q.z(), q.z() - p.b.z());
      const float ox = std::max(dr, 0.0f), oz = std::max(dz, 0.0f);
      return std::sqrt(ox * ox + oz * oz) + std::min(std::max(dr, dz), 0.0f);
    }
    case Shape::kEllipsoid: {
      // Distance in the space where the ellipsoid is a sphere, scaled back by the smaller axis
      // factor: a lower bound outside (conservative for clearance), exact for a sphere.
      // Outside, the distance is at least the gap to the bounding cylinder, too; the largest
      // of these lower bounds is returned (the grid's bounding-circle pruning relies on it).
      const float inv = 1.0f / p.squash;
      const V3 v(q.x() - p.a.x(), q.y() - p.a.y(), (q.z() - p.a.z()) * inv);
      const float scaled = (v.norm() - p.radius) * std::min(1.0f, p.squash);
      if (scaled <= 0) return scaled;
      const float h = std::hypot(v.x(), v.y()) - p.radius;
      const float vz = std::fabs(q.z() - p.a.z()) - p.radius * p.squash;
      return std::max({scaled, h, vz});
    }
    case Shape::kCone: {
      // Solid of revolution: 2-D distance from (radial r, depth below apex w) to the triangle
      // apex (0, 0), rim (R, H), base centre (0, H).
      const float h = p.a.z() - p.b.z();
      const float r = std::hypot(q.x() - p.a.x(), q.y() - p.a.y());
      const float w = q.z() - p.b.z();
      auto seg = [](float px, float py, float ax, float ay, float bx, float by) {
        const float ux = bx - ax, uy = by - ay;
        const float s = std::clamp(((px - ax) * ux + (py - ay) * uy) / (ux * ux + uy * uy), 0.0f, 1.0f);
        return std::hypot(px - ax - s * ux, py - ay - s * uy);
      };
      const float d1 = seg(r, w, 0, 0, p.radius, h);
      const float d2 = seg(r, w, p.radius, h, 0, h);
      const float dist = std::min(d1, d2);
      const bool inside = w >= 0 && w <= h && r <= p.radius * w / h;
      return inside ? -dist : dist;
    }
    case Shape::kCapsule: {
      const V3 ba = p.b - p.a;
      const float s = std::clamp((q - p.a).dot(ba) / ba.dot(ba), 0.0f, 1.0f);
      return (q - (p.a + s * ba)).norm() - p.radius;
    }
  }
  return kBig;
}

// ---------------------------------------------------------------------------------------------
// Generation

void Environment::add(const Primitive& p) { prims_.push_back(p); }

Environment Environment::generate(Kind kind, uint64_t seed, double density) {
  Environment w;
  w.kind_ = kind;
  w.seed_ = seed;
  const KindSetup& s = kSetup[static_cast<int>(kind)];
  w.fence_ = s.fence_m;
  w.spawn_clear_ = s.spawn_clear_m;
  const uint64_t terrain_seed = seed * 31 + static_cast<uint64_t>(kind) + 1;

  // Height field.
  w.hf_step_ = static_cast<float>(s.hf_step_m);
  w.hf_n_ = static_cast<int>(std::lround(2 * s.hf_half_m / s.hf_step_m)) + 1;
  w.hf_origin_ = static_cast<float>(-s.hf_half_m);
  auto terrain = [&](double n, double e) -> double {
    switch (kind) {
      case Kind::kForest:
      case Kind::kUnderstorey:
        return fractal(terrain_seed, n, e, {{22.0, 0.55}, {7.0, 0.15}});
      case Kind::kMountain: {
        // A valley rising to the north-east into ridges, plus rolling bumps.
        const double slope = 0.18 * n + 0.08 * e;
        const double ridge = 1.0 - std::fabs(value_noise(terrain_seed, n / 70.0, e / 70.0));
        return slope + 16.0 * ridge * ridge + fractal(terrain_seed + 5, n, e, {{25.0, 2.5}, {9.0, 0.6}});
      }
      case Kind::kPlain:
        return 0.0;
      case Kind::kHillForest: {
        // A hillside: a plane rising at kHillGrade towards a seeded direction, rounded ridges,
        // and banks: tanh of a noise field, so the ground steps kBankM up or down over a few
        // metres (slopes to ~45 deg) between flatter terraces.
        constexpr double kHillGrade = 0.12, kRidgeM = 6.0, kBankM = 2.5, kBankSharpness = 5.0;
        const double dir = 2.0 * kPi * value_noise(terrain_seed + 11, 0.5, 0.5);
        const double along = n * std::cos(dir) + e * std::sin(dir);
        const double ridge = 1.0 - std::fabs(value_noise(terrain_seed, n / 45.0, e / 45.0));
        const double bank = std::tanh(kBankSharpness * value_noise(terrain_seed + 3, n / 30.0, e / 30.0));
        return kHillGrade * along + kRidgeM * ridge * ridge + kBankM * bank +
               fractal(terrain_seed + 5, n, e, {{18.0, 0.8}, {7.0, 0.15}});
      }
    }
    return 0.0;
  };
  const double h0 = terrain(0, 0);
  w.hf_.resize(static_cast<std::size_t>(w.hf_n_) * static_cast<std::size_t>(w.hf_n_));
  for (int i = 0; i < w.hf_n_; ++i) {
    for (int j = 0; j < w.hf_n_; ++j) {
      const double n = w.hf_origin_ + i * s.hf_step_m, e = w.hf_origin_ + j * s.hf_step_m;
      w.hf_[static_cast<std::size_t>(i * w.hf_n_ + j)] = static_cast<float>(terrain(n, e) - h0);
    }
  }
  auto ground = [&](double n, double e) { return static_cast<double>(w.height_at(static_cast<float>(n), static_cast<float>(e))); };

  Rng rng(seed * 0x100000001B3ull + static_cast<uint64_t>(kind) * 977 + 17);
  const double P = s.populate_m;
  const double area = 4 * P * P;
  DiscSet discs(P + 5, 2.0);
  auto spawn_free = [&](double n, double e, double r) { return std::hypot(n, e) > s.spawn_clear_m + r; };
  auto uniform_point = [&](double& n, double& e) {
    n = rng.range(-P, P);
    e = rng.range(-P, P);
  };

  auto cylinder = [&](Role role, Material m, double n, double e, double r, double z_top, double z_bottom) {
    Primitive p;
    p.shape = Shape::kCylinder;
    p.role = role;
    p.material = m;
    p.a = V3(static_cast<float>(n), static_cast<float>(e), static_cast<float>(z_top));
    p.b = V3(static_cast<float>(n), static_cast<float>(e), static_cast<float>(z_bottom));
    p.radius = static_cast<float>(r);
    w.add(p);
  };
  auto ellipsoid = [&](Role role, Material m, double n, double e, double z, double r, double squash) {
    Primitive p;
    p.shape = Shape::kEllipsoid;
    p.role = role;
    p.material = m;
    p.a = V3(static_cast<float>(n), static_cast<float>(e), static_cast<float>(z));
    p.b = p.a;
    p.radius = static_cast<float>(r);
    p.squash = static_cast<float>(squash);
    w.add(p);
  };
  auto capsule = [&](Role role, Material m, const V3& a, const V3& b, double r) {
    Primitive p;
    p.shape = Shape::kCapsule;
    p.role = role;
    p.material = m;
    p.a = a;
    p.b = b;
    p.radius = static_cast<float>(r);
    w.add(p);
  };
  auto cone = [&](Role role, Material m, double n, double e, double z_base, double z_apex, double r) {
    Primitive p;
    p.shape = Shape::kCone;
    p.role = role;
    p.material = m;
    p.a = V3(static_cast<float>(n), static_cast<float>(e), static_cast<float>(z_base));
    p.b = V3(static_cast<float>(n), static_cast<float>(e), static_cast<float>(z_apex));
    p.radius = static_cast<float>(r);
    w.add(p);
  };

  if (kind == Kind::kForest || kind == Kind::kHillForest || kind == Kind::kUnderstorey) {
    // Trunks: dart throwing, gap >= 1.4 m between bark surfaces so a 0.68 m vehicle fits.
    constexpr double kTrunkDensity = 0.05;   // per m^2
    constexpr double kTrunkGapM = 1.4;
    constexpr double kCanopyBaseM = 7.0;     // no crown reaches lower than this above ground
    // The understorey grows where old trees are fewer: a share of the forest's trunks.
    constexpr double kUnderstoreyTrunkShare = 0.6;
    const double trunk_density = kTrunkDensity * density * (kind == Kind::kUnderstorey ? kUnderstoreyTrunkShare : 1.0);
    const int target = static_cast<int>(trunk_density * area);
    int placed = 0;
    for (int attempt = 0; attempt < target * 20 && placed < target; ++attempt) {
      double n, e;
      uniform_point(n, e);
      const double u = rng.uniform();
      const double r = 0.12 + 0.45 * u * u;
      if (!spawn_free(n, e, r) || !discs.free(n, e, r, kTrunkGapM, 0.6)) continue;
      discs.add(n, e, r);
      ++placed;
      const double g = ground(n, e);
      const double height = rng.range(14.0, 26.0);
      cylinder(Role::kTrunk, Material::kBark, n, e, r, -(g + height), -(g - 0.5));
      // Crowns: one or two flattened ellipsoids near the top, never below the canopy base.
      const int crowns = 1 + static_cast<int>(rng.next() % 2);
      for (int c = 0; c < crowns; ++c) {
        const double cr = rng.range(2.0, 4.5) * (0.7 + r);
        const double squash = rng.range(0.4, 0.6);
        double centre = g + height * rng.range(0.62, 0.85);
        centre = std::max(centre, g + kCanopyBaseM + cr * squash + 0.2);
        const double off_n = rng.range(-0.8, 0.8), off_e = rng.range(-0.8, 0.8);
        ellipsoid(Role::kCrown, Material::kFoliage, n + off_n, e + off_e, -centre, cr, squash);
      }
    }
    // Undergrowth bushes, clear of the trunks.
    constexpr double kBushDensity = 0.02;
    const int bushes = static_cast<int>(kBushDensity * area);
    for (int b = 0; b < bushes; ++b) {
      double n, e;
      uniform_point(n, e);
      const double r = rng.range(0.3, 0.9);
      if (!spawn_free(n, e, r) || !discs.free(n, e, r, 0.3, 0.6)) continue;
      const double squash = rng.range(0.55, 0.8);
      ellipsoid(Role::kBush, Material::kBush, n, e, -(ground(n, e) + 0.35 * r * squash), r, squash);
    }
    // Fallen logs lying on the ground.
    constexpr double kLogDensity = 0.002;
    const int logs = static_cast<int>(kLogDensity * area);
    for (int l = 0; l < logs; ++l) {
      double n, e;
      uniform_point(n, e);
      const double len = rng.range(3.0, 7.0), ang = rng.range(0, 2 * kPi), r = rng.range(0.15, 0.3);
      const double n2 = n + len * std::cos(ang), e2 = e + len * std::sin(ang);
      {
        // Closest point of the log's axis to the spawn point.
        const double ux = n2 - n, uy = e2 - e;
        const double s01 = std::clamp(-(n * ux + e * uy) / (ux * ux + uy * uy), 0.0, 1.0);
        if (!spawn_free(n + s01 * ux, e + s01 * uy, r + 0.2)) continue;
      }
      capsule(Role::kLog, Material::kWood,
              V3(static_cast<float>(n), static_cast<float>(e), static_cast<float>(-(ground(n, e) + r * 0.7))),
              V3(static_cast<float>(n2), static_cast<float>(e2), static_cast<float>(-(ground(n2, e2) + r * 0.7))), r);
    }
    if (kind == Kind::kUnderstorey) {
      // Young broadleaf trees between the old ones: a thin stem and one crown of the canopy's
      // foliage that fills flight height. Their crowns keep the trunks' gap from every other
      // tree, so the vehicle still fits between any two.
      constexpr double kSaplingDensity = 0.03;             // attempts per m^2
      constexpr double kCrownMinM = 0.5, kCrownMaxM = 1.2;  // horizontal semi-axis
      constexpr double kCrownBottomMinM = 0.5, kCrownBottomMaxM = 1.5;   // above the ground
      constexpr double kStemMinM = 0.03, kStemMaxM = 0.06;  // stem radius
      const int saplings = static_cast<int>(kSaplingDensity * area);
      for (int k = 0; k < saplings; ++k) {
        double n, e;
        uniform_point(n, e);
        const double cr = rng.range(kCrownMinM, kCrownMaxM);
        if (!spawn_free(n, e, cr) || !discs.free(n, e, cr, kTrunkGapM, kCrownMaxM)) continue;
        discs.add(n, e, cr);
        const double g = ground(n, e);
        const double squash = rng.range(0.7, 1.0);
        const double centre = g + rng.range(kCrownBottomMinM, kCrownBottomMaxM) + cr * squash;
        cylinder(Role::kSapling, Material::kBark, n, e, rng.range(kStemMinM, kStemMaxM), -centre, -(g - 0.5));
        ellipsoid(Role::kSapling, Material::kFoliage, n, e, -centre, cr, squash);
      }
    }
  } else if (kind == Kind::kMountain) {
    constexpr double kPineDensity = 0.006;
    const int pines = static_cast<int>(kPineDensity * area);
    for (int k = 0; k < pines; ++k) {
      double n, e;
      uniform_point(n, e);
      const double base_r = rng.range(1.2, 2.4);
      if (!spawn_free(n, e, base_r) || !discs.free(n, e, base_r, 1.5, 2.5)) continue;
      discs.add(n, e, base_r);
      const double g = ground(n, e);
      const double height = rng.range(5.0, 11.0);
      const double tr = rng.range(0.12, 0.25);
      cylinder(Role::kPine, Material::kBark, n, e, tr, -(g + height * 0.5), -(g - 0.5));
      // Two or three stacked cones, narrowing upwards.
      const int tiers = 2 + static_cast<int>(rng.next() % 2);
      double base = g + rng.range(1.0, 2.0);
      double r = base_r;
      const double tier_h = (g + height - base) / (tiers * 0.75 + 0.25);
      for (int t = 0; t < tiers; ++t) {
        cone(Role::kPine, Material::kPine, n, e, -base, -(base + tier_h), r);
        base += 0.75 * tier_h;
        r *= 0.72;
      }
    }
    constexpr double kRockDensity = 0.004;
    const int rocks = static_cast<int>(kRockDensity * area);
    for (int k = 0; k < rocks; ++k) {
      double n, e;
      uniform_point(n, e);
      const double r = 0.5 + 2.0 * std::pow(rng.uniform(), 2.0);
      if (!spawn_free(n, e, r) || !discs.free(n, e, r, 1.0, 2.5)) continue;
      discs.add(n, e, r);
      const double squash = rng.range(0.45, 0.8);
      ellipsoid(Role::kRock, Material::kRock, n, e, -(ground(n, e) + 0.1 * r * squash), r, squash);
    }
  } else {
    // Plain field: a few wind turbines and a line of poles on flat grass.
    constexpr int kTurbines = 6;
    constexpr double kTowerHeightM = 36.0, kTowerRadiusM = 1.2, kBladeM = 17.0;
    int placed = 0;
    for (int attempt = 0; attempt < 400 && placed < kTurbines; ++attempt) {
      const double n = rng.range(-0.8 * P, 0.8 * P), e = rng.range(-0.8 * P, 0.8 * P);
      if (!spawn_free(n, e, 25.0) || !discs.free(n, e, kTowerRadiusM, 55.0, kTowerRadiusM)) continue;
      discs.add(n, e, kTowerRadiusM);
      ++placed;
      cylinder(Role::kTurbine, Material::kMetal, n, e, kTowerRadiusM, -kTowerHeightM, 0.5);
      const double yaw = rng.range(0, 2 * kPi);
      const double fn = std::cos(yaw), fe = std::sin(yaw);
      ellipsoid(Role::kTurbine, Material::kMetal, n + 1.0 * fn, e + 1.0 * fe, -(kTowerHeightM + 1.0), 2.4, 0.45);
      const V3 hub(static_cast<float>(n + 3.2 * fn), static_cast<float>(e + 3.2 * fe), static_cast<float>(-(kTowerHeightM + 1.0)));
      const double rotor = rng.range(0, 2 * kPi);
      for (int b = 0; b < 3; ++b) {
        const double ang = rotor + b * 2.0 * static_cast<double>(kPi) / 3.0;
        // Blade in the plane spanned by "left of the rotor axis" and "up".
        const double lat = std::cos(ang) * kBladeM, up = std::sin(ang) * kBladeM;
        const V3 tip(hub.x() + static_cast<float>(-fe * lat), hub.y() + static_cast<float>(fn * lat),
                     hub.z() - static_cast<float>(up));
        capsule(Role::kTurbine, Material::kMetal, hub, tip, 0.7);
      }
    }
    // Poles along a straight line through the field.
    const double line_ang = rng.range(0, kPi);
    const double off = rng.range(12.0, 30.0) * (rng.uniform() < 0.5 ? -1 : 1);
    const double dn = std::cos(line_ang), de = std::sin(line_ang);
    for (int k = -7; k <= 7; ++k) {
      const double n = -de * off + dn * 28.0 * k, e = dn * off + de * 28.0 * k;
      if (!spawn_free(n, e, 0.2) || !discs.free(n, e, 0.2, 2.0, kTowerRadiusM)) continue;
      cylinder(Role::kPole, Material::kWood, n, e, 0.14, -9.0, 0.5);
    }
  }
  w.finish();
  return w;
}

void Environment::finish() {
  // Bounds.
  min_top_z_ = kBig;
  canopy_base_agl_ = 1e30;
  for (Primitive& p : prims_) {
    switch (p.shape) {
      case Shape::kCylinder:
        p.bound_n = p.a.x(); p.bound_e = p.a.y(); p.bound_r = p.radius;
        p.top_z = p.a.z(); p.bottom_z = p.b.z();
        break;
      case Shape::kEllipsoid:
        p.bound_n = p.a.x(); p.bound_e = p.a.y(); p.bound_r = p.radius;
        p.top_z = p.a.z() - p.radius * p.squash; p.bottom_z = p.a.z() + p.radius * p.squash;
        break;
      case Shape::kCone:
        p.bound_n = p.a.x(); p.bound_e = p.a.y(); p.bound_r = p.radius;
        p.top_z = p.b.z(); p.bottom_z = p.a.z();
        break;
      case Shape::kCapsule:
        p.bound_n = 0.5f * (p.a.x() + p.b.x()); p.bound_e = 0.5f * (p.a.y() + p.b.y());
        p.bound_r = 0.5f * std::hypot(p.a.x() - p.b.x(), p.a.y() - p.b.y()) + p.radius;
        p.top_z = std::min(p.a.z(), p.b.z()) - p.radius; p.bottom_z = std::max(p.a.z(), p.b.z()) + p.radius;
        break;
    }
    min_top_z_ = std::min(min_top_z_, p.top_z);
    if (p.role == Role::kCrown) {
      const double agl = -static_cast<double>(p.bottom_z) - ground_height(p.a.x(), p.a.y());
      canopy_base_agl_ = std::min(canopy_base_agl_, agl);
    }
  }
  // Height-field Lipschitz bound (max slope of the bilinear surface) and maximum.
  float lx = 0, ly = 0;
  hf_max_ = -kBig;
  hf_min_ = kBig;
  for (int i = 0; i < hf_n_; ++i) {
    for (int j = 0; j < hf_n_; ++j) {
      const float h = hf_[static_cast<std::size_t>(i * hf_n_ + j)];
      hf_max_ = std::max(hf_max_, h);
      hf_min_ = std::min(hf_min_, h);
      if (i + 1 < hf_n_) lx = std::max(lx, std::fabs(hf_[static_cast<std::size_t>((i + 1) * hf_n_ + j)] - h));
      if (j + 1 < hf_n_) ly = std::max(ly, std::fabs(hf_[static_cast<std::size_t>(i * hf_n_ + j + 1)] - h));
    }
  }
  hf_lipschitz_ = std::hypot(lx, ly) / hf_step_;
  blk_n_ = (hf_n_ - 1 + kBlock - 1) / kBlock;
  blk_max_.assign(static_cast<std::size_t>(blk_n_) * static_cast<std::size_t>(blk_n_), -kBig);
  blk_lip_.assign(blk_max_.size(), 0.0f);
  for (int i = 0; i + 1 < hf_n_; ++i) {
    for (int j = 0; j + 1 < hf_n_; ++j) {
      // Cell (i, j): its bilinear patch's slope is bounded by its edge differences.
      const float h00 = hf_[static_cast<std::size_t>(i * hf_n_ + j)], h01 = hf_[static_cast<std::size_t>(i * hf_n_ + j + 1)];
      const float h10 = hf_[static_cast<std::size_t>((i + 1) * hf_n_ + j)], h11 = hf_[static_cast<std::size_t>((i + 1) * hf_n_ + j + 1)];
      const float cx = std::max(std::fabs(h10 - h00), std::fabs(h11 - h01));
      const float cy = std::max(std::fabs(h01 - h00), std::fabs(h11 - h10));
      float& l = blk_lip_[static_cast<std::size_t>((i / kBlock) * blk_n_ + j / kBlock)];
      l = std::max(l, std::hypot(cx, cy) / hf_step_);
    }
  }
  for (int i = 0; i < hf_n_; ++i) {
    for (int j = 0; j < hf_n_; ++j) {
      const float h = hf_[static_cast<std::size_t>(i * hf_n_ + j)];
      // A sample on a block border belongs to both neighbours.
      for (int bi = std::max(0, (i - 1) / kBlock); bi <= std::min(blk_n_ - 1, i / kBlock); ++bi) {
        for (int bj = std::max(0, (j - 1) / kBlock); bj <= std::min(blk_n_ - 1, j / kBlock); ++bj) {
          float& m = blk_max_[static_cast<std::size_t>(bi * blk_n_ + bj)];
          m = std::max(m, h);
        }
      }
    }
  }

  // Highest corner of every height-field cell: rays passing above it skip the exact test.
  const int cells_n = hf_n_ - 1;
  cell_max_.assign(static_cast<std::size_t>(cells_n) * static_cast<std::size_t>(cells_n), -kBig);
  for (int i = 0; i < cells_n; ++i) {
    for (int j = 0; j < cells_n; ++j) {
      const std::size_t k = static_cast<std::size_t>(i * hf_n_ + j);
      const auto n = static_cast<std::size_t>(hf_n_);
      cell_max_[static_cast<std::size_t>(i * cells_n + j)] = std::max({hf_[k], hf_[k + 1], hf_[k + n], hf_[k + n + 1]});
    }
  }

  // Grid.
  const KindSetup& s = kSetup[static_cast<int>(kind_)];
  grid_cell_ = static_cast<float>(s.grid_cell_m);
  float half = static_cast<float>(s.populate_m) + 25.0f;   // blades and crowns reach beyond
  grid_n_ = static_cast<int>(std::ceil(2 * half / grid_cell_));
  grid_origin_ = -0.5f * static_cast<float>(grid_n_) * grid_cell_;
  const auto cells = static_cast<std::size_t>(grid_n_) * static_cast<std::size_t>(grid_n_);
  std::vector<uint32_t> counts(cells + 1, 0);
  auto cell_range = [&](const Primitive& p, int& i0, int& i1, int& j0, int& j1) {
    auto idx = [&](float x) { return std::clamp(static_cast<int>(std::floor((x - grid_origin_) / grid_cell_)), 0, grid_n_ - 1); };
    i0 = idx(p.bound_n - p.bound_r); i1 = idx(p.bound_n + p.bound_r);
    j0 = idx(p.bound_e - p.bound_r); j1 = idx(p.bound_e + p.bound_r);
  };
  for (const Primitive& p : prims_) {
    int i0, i1, j0, j1;
    cell_range(p, i0, i1, j0, j1);
    for (int i = i0; i <= i1; ++i)
      for (int j = j0; j <= j1; ++j) ++counts[static_cast<std::size_t>(i * grid_n_ + j)];
  }
  cell_start_.assign(cells + 1, 0);
  for (std::size_t c = 0; c < cells; ++c) cell_start_[c + 1] = cell_start_[c] + counts[c];
  cell_items_.assign(cell_start_[cells], CellItem{});
  std::vector<uint32_t> fill(cell_start_.begin(), cell_start_.end() - 1);
  for (std::size_t k = 0; k < prims_.size(); ++k) {
    int i0, i1, j0, j1;
    cell_range(prims_[k], i0, i1, j0, j1);
    for (int i = i0; i <= i1; ++i)
      for (int j = j0; j <= j1; ++j) {
        cell_items_[fill[static_cast<std::size_t>(i * grid_n_ + j)]++] =
            CellItem{prims_[k].top_z, prims_[k].bottom_z, prims_[k].bound_n, prims_[k].bound_e, prims_[k].bound_r,
                     static_cast<uint32_t>(k)};
      }
  }
  // Lowest-reaching first: a ray walk stops scanning a cell at the first item entirely above it.
  for (std::size_t c = 0; c < cells; ++c) {
    std::sort(cell_items_.begin() + cell_start_[c], cell_items_.begin() + cell_start_[c + 1],
              [](const CellItem& x, const CellItem& y) { return x.bottom_z > y.bottom_z || (x.bottom_z == y.bottom_z && x.index < y.index); });
  }
  // Blocks of obs_blk_cells_^2 cells: item count and the depth range they span.
  obs_blk_cells_ = std::max(1, s.obs_block_cells);
  const int nb = obs_blk_cells_;
  obs_blk_n_ = (grid_n_ + nb - 1) / nb;
  obs_blk_.assign(static_cast<std::size_t>(obs_blk_n_) * static_cast<std::size_t>(obs_blk_n_), ObsBlock{kBig, -kBig, 0});
  for (int i = 0; i < grid_n_; ++i) {
    for (int j = 0; j < grid_n_; ++j) {
      const std::size_t c = static_cast<std::size_t>(i * grid_n_ + j);
      ObsBlock& b = obs_blk_[static_cast<std::size_t>((i / nb) * obs_blk_n_ + j / nb)];
      for (uint32_t it = cell_start_[c]; it < cell_start_[c + 1]; ++it) {
        b.top_z = std::min(b.top_z, cell_items_[it].top_z);
        b.bottom_z = std::max(b.bottom_z, cell_items_[it].bottom_z);
        ++b.count;
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Queries

Census Environment::census() const {
  Census c;
  for (const Primitive& p : prims_) {
    switch (p.role) {
      case Role::kTrunk: ++c.trunks; break;
      case Role::kCrown: ++c.crowns; break;
      case Role::kBush: ++c.bushes; break;
      case Role::kRock: ++c.rocks; break;
      case Role::kLog: ++c.logs; break;
      case Role::kPine: if (p.shape == Shape::kCylinder) ++c.pines; break;
      case Role::kPole: ++c.poles; break;
      case Role::kTurbine: if (p.shape == Shape::kCylinder) ++c.turbines; break;
      case Role::kSapling: if (p.shape == Shape::kCylinder) ++c.saplings; break;
    }
  }
  return c;
}

bool Environment::inside_fence(double north_m, double east_m) const {
  return std::fabs(north_m) <= fence_ && std::fabs(east_m) <= fence_;
}

Eigen::Vector3d Environment::spawn_ned() const { return {0.0, 0.0, -ground_height(0, 0)}; }

float Environment::height_at(float n, float e) const {
  const float lim = static_cast<float>(hf_n_ - 1) - 1e-3f;
  const float fx = std::clamp((n - hf_origin_) / hf_step_, 0.0f, lim);
  const float fy = std::clamp((e - hf_origin_) / hf_step_, 0.0f, lim);
  const int ix = static_cast<int>(fx), iy = static_cast<int>(fy);
  const float tx = fx - static_cast<float>(ix), ty = fy - static_cast<float>(iy);
  const float* r0 = &hf_[static_cast<std::size_t>(ix * hf_n_ + iy)];
  const float* r1 = r0 + hf_n_;
  const float a = r0[0] + (r0[1] - r0[0]) * ty;
  const float b = r1[0] + (r1[1] - r1[0]) * ty;
  return a + (b - a) * tx;
}

double Environment::ground_height(double north_m, double east_m) const {
  return height_at(static_cast<float>(north_m), static_cast<float>(east_m));
}

double Environment::max_ground_height(double north_m, double east_m, double radius_m) const {
  const double blk = static_cast<double>(hf_step_) * kBlock;
  auto idx = [&](double x) { return std::clamp(static_cast<int>(std::floor((x - hf_origin_) / blk)), 0, blk_n_ - 1); };
  const int i0 = idx(north_m - radius_m), i1 = idx(north_m + radius_m);
  const int j0 = idx(east_m - radius_m), j1 = idx(east_m + radius_m);
  float m = -kBig;
  for (int i = i0; i <= i1; ++i)
    for (int j = j0; j <= j1; ++j) m = std::max(m, blk_max_[static_cast<std::size_t>(i * blk_n_ + j)]);
  return m;
}

Material Environment::ground_material(double north_m, double east_m) const {
  switch (kind_) {
    case Kind::kForest:
    case Kind::kHillForest:
    case Kind::kUnderstorey: return Material::kLitter;
    case Kind::kPlain: return Material::kGrass;
    case Kind::kMountain: {
      const double d = 0.5 * hf_step_;
      const double gx = (ground_height(north_m + d, east_m) - ground_height(north_m - d, east_m)) / (2 * d);
      const double gy = (ground_height(north_m, east_m + d) - ground_height(north_m, east_m - d)) / (2 * d);
      return std::hypot(gx, gy) > 0.85 ? Material::kStone : Material::kSnow;
    }
  }
  return Material::kLitter;
}

int Environment::nearest_obstacle(const Eigen::Vector3d& p_ned, double max_m) const {
  const V3 q = p_ned.cast<float>();
  float best = static_cast<float>(max_m);
  int best_k = -1;
  auto idx = [&](float x) { return std::clamp(static_cast<int>(std::floor((x - grid_origin_) / grid_cell_)), 0, grid_n_ - 1); };
  const float m = static_cast<float>(max_m);
  const int i0 = idx(q.x() - m), i1 = idx(q.x() + m), j0 = idx(q.y() - m), j1 = idx(q.y() + m);
  for (int i = i0; i <= i1; ++i) {
    for (int j = j0; j <= j1; ++j) {
      const std::size_t c = static_cast<std::size_t>(i * grid_n_ + j);
      for (uint32_t it = cell_start_[c]; it < cell_start_[c + 1]; ++it) {
        const Primitive& p = prims_[cell_items_[it].index];
        // Cheap lower bounds first: horizontal bounding circle and depth range.
        const float h = std::hypot(q.x() - p.bound_n, q.y() - p.bound_e) - p.bound_r;
        const float v = std::max(p.top_z - q.z(), q.z() - p.bottom_z);
        if (h >= best || v >= best) continue;
        const float d = distance(p, q);
        if (d < best) {
          best = d;
          best_k = static_cast<int>(cell_items_[it].index);
        }
      }
    }
  }
  return best_k;
}

double Environment::clearance(const Eigen::Vector3d& p_ned, double max_m) const {
  const int k = nearest_obstacle(p_ned, max_m);
  if (k < 0) return max_m;
  return std::min(static_cast<double>(distance(prims_[static_cast<std::size_t>(k)], p_ned.cast<float>())), max_m);
}

bool Environment::raycast_obstacles(const V3& o, const V3& d, float t_max, Hit& hit) const {
  if (prims_.empty()) return false;
  const float g0 = grid_origin_, g1 = grid_origin_ + static_cast<float>(grid_n_) * grid_cell_;
  float t0 = 0, t1 = t_max;
  for (int a = 0; a < 2; ++a) {
    if (std::fabs(d[a]) < 1e-9f) {
      if (o[a] < g0 || o[a] > g1) return false;
    } else {
      float ta = (g0 - o[a]) / d[a], tb = (g1 - o[a]) / d[a];
      if (ta > tb) std::swap(ta, tb);
      t0 = std::max(t0, ta);
      t1 = std::min(t1, tb);
    }
  }
  // Above every obstacle and climbing: nothing further can be hit.
  if (d.z() < 0) {
    const float t_above = (min_top_z_ - o.z()) / d.z();
    if (t_above < 0) return false;
    t1 = std::min(t1, t_above);
  } else if (o.z() < min_top_z_ && d.z() > 0) {
    t0 = std::max(t0, (min_top_z_ - o.z()) / d.z());
  }
  if (t0 > t1) return false;
  const int sx = d.x() > 0 ? 1 : -1, sy = d.y() > 0 ? 1 : -1;
  const float inf = kBig;
  const bool mx = std::fabs(d.x()) > 1e-9f, my = std::fabs(d.y()) > 1e-9f;
  const float idx = mx ? 1.0f / d.x() : 0.0f, idy = my ? 1.0f / d.y() : 0.0f;
  // Horizontal line of the ray, for the bounding-circle pre-test: a primitive whose circle the
  // line misses cannot be hit (margin against rounding).
  const float dh2 = d.x() * d.x() + d.y() * d.y();
  float best = t1;
  int best_k = -1;
  V3 best_n(0, 0, -1);
  // Cells of one block (rows i0..i1, columns j0..j1) along [t_from, t_to]; returns false when
  // the walk ended because the hit (or the range end) lies behind the current cell.
  auto walk_cells = [&](int i0, int i1, int j0, int j1, float t_from, float t_to) {
    const float xs = o.x() + d.x() * t_from, ys = o.y() + d.y() * t_from;
    int ix = std::clamp(ifloor((xs - g0) / grid_cell_), i0, i1);
    int iy = std::clamp(ifloor((ys - g0) / grid_cell_), j0, j1);
    float tmx = mx ? (g0 + static_cast<float>(ix + (sx > 0 ? 1 : 0)) * grid_cell_ - o.x()) * idx : inf;
    float tmy = my ? (g0 + static_cast<float>(iy + (sy > 0 ? 1 : 0)) * grid_cell_ - o.y()) * idy : inf;
    const float dtx = mx ? grid_cell_ * std::fabs(idx) : inf, dty = my ? grid_cell_ * std::fabs(idy) : inf;
    float t_enter = t_from;
    for (int step = 0; step < 2 * (i1 - i0 + j1 - j0 + 2); ++step) {
      const std::size_t c = static_cast<std::size_t>(ix * grid_n_ + iy);
      const float exit = std::min({tmx, tmy, t_to});
      // Depth range the ray covers inside this cell: primitives entirely above or below it are
      // skipped without the shape test.
      const float za = o.z() + d.z() * t_enter, zb = o.z() + d.z() * std::min(exit, best);
      const float zlo = std::min(za, zb), zhi = std::max(za, zb);
      const uint32_t end = cell_start_[c + 1];
      for (uint32_t it = cell_start_[c]; it < end; ++it) {
        const CellItem& item = cell_items_[it];
        if (item.bottom_z < zlo) break;      // this and every later item lie above the ray
        if (item.top_z > zhi) continue;      // below the ray
        const float cx = item.bound_n - o.x(), cy = item.bound_e - o.y();
        const float cross = cx * d.y() - cy * d.x();
        const float r = item.bound_r * 1.001f + 1e-3f;
        if (cross * cross > r * r * dh2) continue;   // the horizontal line misses the circle
        float t;
        V3 nrm(0, 0, -1);
        if (intersect_shape(prims_[item.index], o, d, kRayEps, best, t, nrm)) {
          best = t;
          best_k = static_cast<int>(item.index);
          best_n = nrm;
        }
      }
      t_enter = exit;
      if (exit >= best) return false;   // the hit (or the range end) lies inside this cell
      if (exit >= t_to) return true;
      if (tmx < tmy) {
        ix += sx;
        tmx += dtx;
      } else {
        iy += sy;
        tmy += dty;
      }
      if (ix < i0 || iy < j0 || ix > i1 || iy > j1) return true;
    }
    return true;
  };
  if (obs_blk_cells_ <= 1) {   // dense worlds: no coarse level
    walk_cells(0, grid_n_ - 1, 0, grid_n_ - 1, t0, t1);
  } else {
  // Coarse walk over blocks of obs_blk_cells_^2 cells; a block is entered only when it
  // holds primitives whose depth range meets the ray's inside the block.
  const int nb = obs_blk_cells_;
  const float bsz = grid_cell_ * static_cast<float>(nb);
  const float xs = o.x() + d.x() * t0, ys = o.y() + d.y() * t0;
  int bi = std::clamp(ifloor((xs - g0) / bsz), 0, obs_blk_n_ - 1);
  int bj = std::clamp(ifloor((ys - g0) / bsz), 0, obs_blk_n_ - 1);
  float tbx = mx ? (g0 + static_cast<float>(bi + (sx > 0 ? 1 : 0)) * bsz - o.x()) * idx : inf;
  float tby = my ? (g0 + static_cast<float>(bj + (sy > 0 ? 1 : 0)) * bsz - o.y()) * idy : inf;
  const float dbx = mx ? bsz * std::fabs(idx) : inf, dby = my ? bsz * std::fabs(idy) : inf;
  float t_enter = t0;
  for (int step = 0; step < 2 * obs_blk_n_ + 2; ++step) {
    const float exit = std::min({tbx, tby, best});
    const ObsBlock& b = obs_blk_[static_cast<std::size_t>(bi * obs_blk_n_ + bj)];
    const float za = o.z() + d.z() * t_enter, zb = o.z() + d.z() * exit;
    if (b.count > 0 && std::max(za, zb) >= b.top_z && std::min(za, zb) <= b.bottom_z) {
      const int i0 = bi * nb, j0 = bj * nb;
      if (!walk_cells(i0, std::min(i0 + nb, grid_n_) - 1, j0, std::min(j0 + nb, grid_n_) - 1, t_enter,
                      exit)) {
        break;
      }
    }
    if (exit >= best) break;
    t_enter = exit;
    if (tbx < tby) {
      bi += sx;
      tbx += dbx;
    } else {
      bj += sy;
      tby += dby;
    }
    if (bi < 0 || bj < 0 || bi >= obs_blk_n_ || bj >= obs_blk_n_) break;
  }
  }
  if (best_k < 0) return false;
  hit.t = best;
  hit.point = o + best * d;
  hit.normal = best_n;
  hit.primitive = best_k;
  hit.material = prims_[static_cast<std::size_t>(best_k)].material;
  return true;
}

// First t in [ta, tb] where the ray meets the bilinear patch of height-field cell (i, j), solved
// exactly: along a straight line the patch height is quadratic in t, and so is the gap.
bool Environment::cell_hit(int i, int j, const V3& o, const V3& d, float ta, float tb, float& t_hit) const {
  const std::size_t k = static_cast<std::size_t>(i * hf_n_ + j);
  const float h00 = hf_[k], h01 = hf_[k + 1], h10 = hf_[k + static_cast<std::size_t>(hf_n_)],
              h11 = hf_[k + static_cast<std::size_t>(hf_n_) + 1];
  const float inv = 1.0f / hf_step_;
  // Local coordinates (0..1 across the cell) at ta, and their rates per metre of ray.
  const float ua = (o.x() + d.x() * ta - (hf_origin_ + static_cast<float>(i) * hf_step_)) * inv;
  const float va = (o.y() + d.y() * ta - (hf_origin_ + static_cast<float>(j) * hf_step_)) * inv;
  const float du = d.x() * inv, dv = d.y() * inv;
  const float hx = h10 - h00, hy = h01 - h00, hxy = h00 - h10 - h01 + h11;
  // gap(s) = alt(ta + s) - h(ta + s) = c + b s + a s^2.
  const float c = -(o.z() + d.z() * ta) - (h00 + hx * ua + hy * va + hxy * ua * va);
  const float b = -d.z() - (hx * du + hy * dv + hxy * (ua * dv + va * du));
  const float a = -hxy * du * dv;
  const float len = tb - ta;
  if (c <= 0) {   // already at or below the surface where the ray enters the cell
    t_hit = ta;
    return true;
  }
  const float g_end = c + len * (b + a * len);
  float s;
  if (g_end <= 0) {
    // One sign change in (0, len]: the smaller root of the quadratic in the interval.
    if (std::fabs(a) * len < 1e-6f * std::fabs(b)) {
      s = -c / b;
    } else {
      const float disc = std::max(0.0f, b * b - 4 * a * c);
      const float q = -0.5f * (b + std::copysign(std::sqrt(disc), b));
      const float r1 = q / a, r2 = c / q;
      const float lo = std::min(r1, r2), hi = std::max(r1, r2);
      s = lo >= 0 ? lo : hi;
    }
    s = std::clamp(s, 0.0f, len);
  } else {
    // Both ends above: the ray can only touch the patch where a convex gap dips below zero.
    if (a <= 0) return false;
    const float sv = -b / (2 * a);
    if (sv <= 0 || sv >= len || c + sv * (b + a * sv) > 0) return false;
    const float disc = std::max(0.0f, b * b - 4 * a * c);
    s = std::clamp((-b - std::sqrt(disc)) / (2 * a), 0.0f, sv);
  }
  t_hit = ta + s;
  return true;
}

bool Environment::raycast_ground(const V3& o, const V3& d, float t_max, Hit& hit) const {
  const float dh = std::sqrt(d.x() * d.x() + d.y() * d.y());
  const float den_global = hf_lipschitz_ * dh + d.z();   // fastest rate the height gap closes
  auto gap_at = [&](float t) {
    const V3 p = o + t * d;
    return -p.z() - height_at(p.x(), p.y());
  };
  float t = 0;
  if (gap_at(0) <= 0) return false;                 // below ground: nothing sensible to see
  if (den_global <= 1e-7f) return false;            // the gap can never close
  // Skip straight down to the highest terrain level; climbing rays end there.
  if (-o.z() > hf_max_ && d.z() > 0) t = (-o.z() - hf_max_) / d.z();
  if (d.z() < 0) t_max = std::min(t_max, (o.z() + hf_max_) / d.z() * -1.0f + 1e-3f);
  if (t > t_max) return false;
  const float blk_size = hf_step_ * static_cast<float>(kBlock);
  const float grid_end = hf_origin_ + static_cast<float>(hf_n_ - 1) * hf_step_;
  const int cells = hf_n_ - 1;
  // Beyond the height field (constant extension): Lipschitz-safe march, floored so grazing rays
  // do not crawl; an overshoot below the surface is bisected back.
  int budget = 192;
  auto march = [&](float t_to, float& t_hit) -> bool {
    float t_prev = t;
    while (budget-- > 0) {
      const float gap = gap_at(t);
      if (gap < 0.004f + 0.001f * t) {
        if (gap < 0) {
          float lo = t_prev, hi = t;
          for (int i = 0; i < 10; ++i) {
            const float mid = 0.5f * (lo + hi);
            if (gap_at(mid) > 0) lo = mid; else hi = mid;
          }
          t = hi;
        }
        t_hit = t;
        return true;
      }
      if (t >= t_to) return false;
      t_prev = t;
      t = std::min(t + std::max(gap / den_global, 0.03f + 0.04f * t), t_to);
    }
    return false;
  };
  const int sx = d.x() > 0 ? 1 : -1, sy = d.y() > 0 ? 1 : -1;
  const float inf = kBig;
  const bool mx = std::fabs(d.x()) > 1e-9f, my = std::fabs(d.y()) > 1e-9f;
  const float idx = mx ? 1.0f / d.x() : 0.0f, idy = my ? 1.0f / d.y() : 0.0f;
  const float dtx = mx ? hf_step_ * std::fabs(idx) : inf;
  const float dty = my ? hf_step_ * std::fabs(idy) : inf;
  const float inv_step = 1.0f / hf_step_;
  // Exact walk over the cells of one block, [t, t_to].
  auto walk_cells = [&](int bi, int bj, float t_to, float& t_hit) -> bool {
    const V3 p = o + t * d;
    const int i0 = bi * kBlock, i1 = std::min(i0 + kBlock, cells) - 1;
    const int j0 = bj * kBlock, j1 = std::min(j0 + kBlock, cells) - 1;
    int ci = std::clamp(static_cast<int>((p.x() - hf_origin_) * inv_step), i0, i1);
    int cj = std::clamp(static_cast<int>((p.y() - hf_origin_) * inv_step), j0, j1);
    float tnx = mx ? (hf_origin_ + static_cast<float>(ci + (sx > 0 ? 1 : 0)) * hf_step_ - o.x()) * idx : inf;
    float tny = my ? (hf_origin_ + static_cast<float>(cj + (sy > 0 ? 1 : 0)) * hf_step_ - o.y()) * idy : inf;
    float ta = t;
    for (int guard = 0; guard < 2 * kBlock + 2; ++guard) {
      const float tb = std::min({tnx, tny, t_to});
      if (tb >= ta) {
        const float za = -(o.z() + d.z() * ta), zb = -(o.z() + d.z() * tb);
        if (std::min(za, zb) <= cell_max_[static_cast<std::size_t>(ci * cells + cj)] &&
            cell_hit(ci, cj, o, d, ta, tb, t_hit)) {
          return true;
        }
        ta = tb;
      }
      if (tb >= t_to) return false;
      if (tnx < tny) {
        ci += sx;
        tnx += dtx;
      } else {
        cj += sy;
        tny += dty;
      }
      if (ci < i0 || ci > i1 || cj < j0 || cj > j1) return false;
    }
    return false;
  };
  float t_hit = -1;
  bool found = false;
  const V3 p0 = o + t * d;
  const bool inside = p0.x() >= hf_origin_ && p0.x() < grid_end && p0.y() >= hf_origin_ && p0.y() < grid_end;
  if (!inside) {   // starting beyond the height field: plain march to the end
    found = march(t_max, t_hit);
  } else {
    // Where the ray leaves the height field; beyond it the constant extension is marched.
    float t_field = t_max;
    if (mx) t_field = std::min(t_field, ((d.x() > 0 ? grid_end : hf_origin_) - o.x()) * idx);
    if (my) t_field = std::min(t_field, ((d.y() > 0 ? grid_end : hf_origin_) - o.y()) * idy);
    // Block walk (kBlock x kBlock cells) over [t, t_field].
    const float inv_blk = 1.0f / blk_size;
    int bi = std::clamp(static_cast<int>((p0.x() - hf_origin_) * inv_blk), 0, blk_n_ - 1);
    int bj = std::clamp(static_cast<int>((p0.y() - hf_origin_) * inv_blk), 0, blk_n_ - 1);
    float tbx = mx ? (hf_origin_ + static_cast<float>(bi + (sx > 0 ? 1 : 0)) * blk_size - o.x()) * idx : inf;
    float tby = my ? (hf_origin_ + static_cast<float>(bj + (sy > 0 ? 1 : 0)) * blk_size - o.y()) * idy : inf;
    const float dbx = mx ? blk_size * std::fabs(idx) : inf, dby = my ? blk_size * std::fabs(idy) : inf;
    for (int guard = 0; guard < 2 * blk_n_ + 2; ++guard) {
      const float t_exit = std::max(t, std::min({tbx, tby, t_field}));
      const float alt_lo = std::min(-(o.z() + d.z() * t), -(o.z() + d.z() * t_exit));
      const std::size_t blk = static_cast<std::size_t>(bi * blk_n_ + bj);
      // Skip blocks the ray passes above, and blocks where the gap cannot close.
      if (alt_lo <= blk_max_[blk] + 0.01f && blk_lip_[blk] * dh + d.z() > 1e-7f && walk_cells(bi, bj, t_exit, t_hit)) {
        found = true;
        break;
      }
      t = t_exit;
      if (t_exit >= t_field) break;
      if (tbx < tby) {
        bi += sx;
        tbx += dbx;
      } else {
        bj += sy;
        tby += dby;
      }
      if (bi < 0 || bj < 0 || bi >= blk_n_ || bj >= blk_n_) break;
    }
    if (!found && t_field < t_max) {
      t = t_field;
      found = march(t_max, t_hit);
    }
  }
  if (!found) return false;
  t = t_hit;
  if (t > t_max || t <= 0) return false;
  hit.t = t;
  hit.point = o + t * d;
  hit.primitive = -1;
  // Normal from the bilinear gradient.
  const float e = 0.25f * hf_step_;
  const float gx = (height_at(hit.point.x() + e, hit.point.y()) - height_at(hit.point.x() - e, hit.point.y())) / (2 * e);
  const float gy = (height_at(hit.point.x(), hit.point.y() + e) - height_at(hit.point.x(), hit.point.y() - e)) / (2 * e);
  hit.normal = V3(-gx, -gy, -1).normalized();
  hit.material = ground_material(hit.point.x(), hit.point.y());
  return true;
}

bool Environment::raycast(const V3& o, const V3& d, float t_max, Hit& hit) const {
  // Looking down the ground is usually the nearest thing and bounds the obstacle walk; looking
  // level or up the obstacles usually are and bound the ground march.
  if (d.z() > 0.05f) {
    const bool ground = raycast_ground(o, d, t_max, hit);
    if (raycast_obstacles(o, d, ground ? hit.t : t_max, hit)) return true;
    return ground;
  }
  const bool obstacle = raycast_obstacles(o, d, t_max, hit);
  if (raycast_ground(o, d, obstacle ? hit.t : t_max, hit)) return true;
  return obstacle;
}

const char* to_string(Role r) {
  switch (r) {
    case Role::kTrunk: return "trunk";
    case Role::kCrown: return "crown";
    case Role::kBush: return "bush";
    case Role::kRock: return "rock";
    case Role::kLog: return "log";
    case Role::kPine: return "pine";
    case Role::kPole: return "pole";
    case Role::kTurbine: return "turbine";
    case Role::kSapling: return "sapling";
  }
  return "?";
}

const char* Environment::hit_name(const Hit& h) const {
  if (h.primitive < 0 || static_cast<std::size_t>(h.primitive) >= prims_.size()) return "ground";
  return to_string(prims_[static_cast<std::size_t>(h.primitive)].role);
}

double Environment::depth_box_distance(const Eigen::Vector3d& p_ned, const Eigen::Quaterniond& q,
                                       const DepthBox& box, Hit* nearest) const {
  const Eigen::Matrix3d r = q.normalized().toRotationMatrix();
  const V3 fwd = r.col(0).cast<float>().normalized();
  double best = box.length_m;
  for (int iy = -1; iy <= 1; ++iy) {
    for (int iz = -1; iz <= 1; ++iz) {
      const Eigen::Vector3d off = r * Eigen::Vector3d(0, iy * box.half_width_m, iz * box.half_height_m);
      Hit h;
      if (raycast((p_ned + off).cast<float>(), fwd, static_cast<float>(box.length_m), h) && h.t < best) {
        best = static_cast<double>(h.t);
        if (nearest != nullptr) *nearest = h;
      }
    }
  }
  return best;
}

std::vector<Cylinder> Environment::collision_cylinders() const {
  std::vector<Cylinder> out;
  for (const Primitive& p : prims_) {
    if (p.role == Role::kCrown) continue;
    if (p.role == Role::kTurbine && p.shape != Shape::kCylinder) continue;   // nacelle, blades
    if (p.shape == Shape::kCapsule) {
      // A lying log: a row of cylinders one radius apart.
      const V3 ab = p.b - p.a;
      const int n = std::max(2, static_cast<int>(std::ceil(ab.norm() / p.radius)) + 1);
      for (int i = 0; i < n; ++i) {
        const V3 c = p.a + ab * (static_cast<float>(i) / static_cast<float>(n - 1));
        out.push_back({c.x(), c.y(), p.radius, -static_cast<double>(c.z()) + p.radius});
      }
      continue;
    }
    out.push_back({p.bound_n, p.bound_e, p.bound_r, -static_cast<double>(p.top_z)});
  }
  return out;
}

}  // namespace canopy::sitl::env
