// sitl/environments: determinism, density per kind, free spawn, ray and distance queries.
#include "sitl/environments/environments.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>

namespace canopy::sitl::env {
namespace {

using V3 = Eigen::Vector3f;

Primitive make(Shape s, V3 a, V3 b, float r, float squash = 1.0f) {
  Primitive p;
  p.shape = s;
  p.a = a;
  p.b = b;
  p.radius = r;
  p.squash = squash;
  return p;
}

// Brute force over every primitive: the reference the grid walk must match.
bool brute_raycast(const Environment& w, const V3& o, const V3& d, float t_max, float& t, int& k) {
  bool found = false;
  t = t_max;
  for (std::size_t i = 0; i < w.primitives().size(); ++i) {
    float ti;
    V3 n;
    if (intersect(w.primitives()[i], o, d, 1e-4f, t, ti, n)) {
      t = ti;
      k = static_cast<int>(i);
      found = true;
    }
  }
  return found;
}

TEST(Environments, ParseKindAcceptsTheFiveNamesOnly) {
  EXPECT_EQ(parse_kind("forest"), Kind::kForest);
  EXPECT_EQ(parse_kind("mountain"), Kind::kMountain);
  EXPECT_EQ(parse_kind("plain"), Kind::kPlain);
  EXPECT_EQ(parse_kind("hill-forest"), Kind::kHillForest);
  EXPECT_STREQ(kind_name(Kind::kHillForest), "hill-forest");
  EXPECT_EQ(parse_kind("understorey"), Kind::kUnderstorey);
  EXPECT_STREQ(kind_name(Kind::kUnderstorey), "understorey");
  EXPECT_FALSE(parse_kind("understory").has_value());
  EXPECT_FALSE(parse_kind("hill").has_value());
  EXPECT_FALSE(parse_kind("Forest").has_value());
  EXPECT_FALSE(parse_kind("").has_value());
  EXPECT_STREQ(kind_name(Kind::kMountain), "mountain");
}

TEST(Environments, SameSeedGivesSameWorldAndOtherSeedDiffers) {
  for (Kind k : {Kind::kForest, Kind::kMountain, Kind::kPlain, Kind::kHillForest}) {
    const Environment a = Environment::generate(k, 42), b = Environment::generate(k, 42);
    const Environment c = Environment::generate(k, 43);
    ASSERT_EQ(a.primitives().size(), b.primitives().size());
    for (std::size_t i = 0; i < a.primitives().size(); ++i) {
      const Primitive &p = a.primitives()[i], &q = b.primitives()[i];
      ASSERT_EQ(p.shape, q.shape);
      ASSERT_EQ(p.a, q.a);
      ASSERT_EQ(p.b, q.b);
      ASSERT_EQ(p.radius, q.radius);
    }
    bool differs = a.primitives().size() != c.primitives().size();
    for (std::size_t i = 0; !differs && i < a.primitives().size(); ++i) differs = a.primitives()[i].a != c.primitives()[i].a;
    EXPECT_TRUE(differs) << kind_name(k);
    for (double n = -40; n <= 40; n += 7.3) {
      EXPECT_EQ(a.ground_height(n, 0.5 * n), b.ground_height(n, 0.5 * n));
    }
  }
}

TEST(Environments, DensityMatchesEachKind) {
  const Environment forest = Environment::generate(Kind::kForest, 1);
  const Environment mountain = Environment::generate(Kind::kMountain, 1);
  const Environment plain = Environment::generate(Kind::kPlain, 1);
  auto density = [](const Environment& w, Role role) {
    int n = 0;
    const double f = w.fence_half_size_m();
    for (const Primitive& p : w.primitives()) {
      if (p.role == role && p.shape == Shape::kCylinder && std::fabs(p.a.x()) <= f && std::fabs(p.a.y()) <= f) ++n;
    }
    return n / (4 * f * f);
  };
  const double trunks = density(forest, Role::kTrunk);
  EXPECT_GT(trunks, 0.03);   // dense: a trunk every ~20-30 m^2
  EXPECT_LT(trunks, 0.07);
  const Census fc = forest.census();
  EXPECT_GE(fc.crowns, fc.trunks);
  EXPECT_GT(fc.bushes, 100);
  EXPECT_GT(fc.logs, 5);
  EXPECT_TRUE(std::isfinite(forest.canopy_base_agl_m()));
  EXPECT_GE(forest.canopy_base_agl_m(), 6.5);

  const double pines = density(mountain, Role::kPine);
  EXPECT_GT(pines, 0.001);
  EXPECT_LT(pines, trunks / 3);   // sparse
  EXPECT_GT(mountain.census().rocks, 20);
  double lo = 1e9, hi = -1e9;
  for (double n = -60; n <= 60; n += 5) {
    for (double e = -60; e <= 60; e += 5) {
      lo = std::min(lo, mountain.ground_height(n, e));
      hi = std::max(hi, mountain.ground_height(n, e));
    }
  }
  EXPECT_GT(hi - lo, 15.0) << "a mountain needs relief";

  const Census pc = plain.census();
  EXPECT_GE(pc.turbines, 3);
  EXPECT_LE(pc.turbines, 6);
  EXPECT_GT(pc.poles, 3);
  EXPECT_EQ(pc.trunks + pc.bushes + pc.pines, 0);
  EXPECT_EQ(plain.ground_height(37.0, -12.0), 0.0);
}

// Share of the fenced area (1 m grid) whose ground slope exceeds max_grade (rise over run).
double steep_share(const Environment& w, double max_grade) {
  const double f = w.fence_half_size_m(), d = 0.5;
  int steep = 0, all = 0;
  for (double n = -f; n <= f; n += 1.0) {
    for (double e = -f; e <= f; e += 1.0) {
      const double gn = (w.ground_height(n + d, e) - w.ground_height(n - d, e)) / (2 * d);
      const double ge = (w.ground_height(n, e + d) - w.ground_height(n, e - d)) / (2 * d);
      steep += std::hypot(gn, ge) > max_grade ? 1 : 0;
      ++all;
    }
  }
  return static_cast<double>(steep) / all;
}

TEST(Environments, HillForestIsTheForestOnSlopesTheFlatForestLacks) {
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    const Environment flat = Environment::generate(Kind::kForest, seed);
    const Environment hill = Environment::generate(Kind::kHillForest, seed);
    // The same kind of wood: dense trunks under a canopy, undergrowth and logs.
    const Census fc = flat.census(), hc = hill.census();
    EXPECT_GT(hc.trunks, 0.8 * fc.trunks) << "seed " << seed;
    EXPECT_GT(hc.bushes, 100);
    EXPECT_GT(hc.logs, 5);
    EXPECT_EQ(hc.pines + hc.rocks + hc.turbines, 0);
    EXPECT_GE(hill.canopy_base_agl_m(), 6.5);
    EXPECT_EQ(hill.ground_material(3, 4), Material::kLitter);
    // Slopes of 30 deg (grade 0.58) and more: a few per cent of the hillside, none in the forest.
    const double hill_steep = steep_share(hill, 0.58), flat_steep = steep_share(flat, 0.58);
    EXPECT_GT(hill_steep, 0.02) << "seed " << seed;
    EXPECT_LT(hill_steep, 0.5) << "seed " << seed;
    EXPECT_EQ(flat_steep, 0.0) << "seed " << seed;
    std::printf("seed %llu: ground steeper than 30 deg on %.1f %% of the hill forest, %.1f %% of the forest\n",
                static_cast<unsigned long long>(seed), 100 * hill_steep, 100 * flat_steep);
  }
}

// Foliage (the canopy's material) whose vertical extent meets [lo, hi] m above its ground.
int foliage_between(const Environment& w, double lo, double hi) {
  int n = 0;
  for (const Primitive& p : w.primitives()) {
    if (p.material != Material::kFoliage) continue;
    const double g = w.ground_height(p.a.x(), p.a.y());
    if (-p.bottom_z - g < hi && -p.top_z - g > lo) ++n;
  }
  return n;
}

TEST(Environments, UnderstoreyPutsLeavesAtFlightHeightWhereTheForestHasNone) {
  constexpr double kFlightLowM = 1.0, kFlightHighM = 3.0;   // the expert's usual band
  constexpr double kGapM = 1.4;                             // between any two trees
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    const Environment flat = Environment::generate(Kind::kForest, seed);
    const Environment under = Environment::generate(Kind::kUnderstorey, seed);
    const Census fc = flat.census(), uc = under.census();
    // Fewer old trees, the same canopy height, young trees between them; nothing of the mountain.
    EXPECT_GT(uc.trunks, 0.5 * fc.trunks) << "seed " << seed;
    EXPECT_LT(uc.trunks, 0.7 * fc.trunks) << "seed " << seed;
    EXPECT_GT(uc.saplings, 150) << "seed " << seed;
    EXPECT_EQ(fc.saplings, 0);
    EXPECT_EQ(uc.pines + uc.rocks + uc.turbines, 0);
    EXPECT_GE(under.canopy_base_agl_m(), 6.5);
    for (const Primitive& p : under.primitives()) {
      EXPECT_NE(p.material, Material::kPine);
      EXPECT_NE(p.shape, Shape::kCone);
    }
    EXPECT_EQ(foliage_between(flat, kFlightLowM, kFlightHighM), 0) << "seed " << seed;
    EXPECT_GE(foliage_between(under, kFlightLowM, kFlightHighM), uc.saplings) << "seed " << seed;
    // A vehicle still fits between any two trees: crowns and trunks keep the gap.
    std::vector<const Primitive*> trees;
    for (const Primitive& p : under.primitives()) {
      if (p.role == Role::kTrunk || (p.role == Role::kSapling && p.shape == Shape::kEllipsoid)) trees.push_back(&p);
    }
    int closest_pairs = 0;
    for (std::size_t i = 0; i < trees.size(); ++i) {
      for (std::size_t j = i + 1; j < trees.size(); ++j) {
        const Primitive &a = *trees[i], &b = *trees[j];
        const double gap = std::hypot(a.bound_n - b.bound_n, a.bound_e - b.bound_e) - a.bound_r - b.bound_r;
        if (gap < kGapM - 1e-3) ++closest_pairs;
      }
    }
    EXPECT_EQ(closest_pairs, 0) << "seed " << seed;
  }
  // A vehicle inside a young tree's crown collides (the crown is collision geometry).
  const Environment w = Environment::generate(Kind::kUnderstorey, 2);
  World world = w.to_world();
  for (const Primitive& p : w.primitives()) {
    if (p.role != Role::kSapling || p.shape != Shape::kEllipsoid) continue;
    RigidState s;
    s.time_us = 1000;
    s.position_ned = Eigen::Vector3d(p.a.x() + 0.5 * p.radius, p.a.y(), p.a.z());
    const auto ev = world.check(s);
    ASSERT_TRUE(ev.has_value());
    EXPECT_GE(ev->obstacle, 0);
    break;
  }
}

TEST(Environments, SpawnPointIsClearForEveryKindAndSeed) {
  for (Kind k : {Kind::kForest, Kind::kMountain, Kind::kPlain, Kind::kHillForest, Kind::kUnderstorey}) {
    for (uint64_t seed = 1; seed <= 6; ++seed) {
      const Environment w = Environment::generate(k, seed);
      const Eigen::Vector3d s = w.spawn_ned();
      EXPECT_NEAR(s.z(), -w.ground_height(0, 0), 1e-9);
      for (double up = 0.5; up <= 5.0; up += 0.5) {
        EXPECT_GT(w.clearance(s - Eigen::Vector3d(0, 0, up), 20.0), w.spawn_clear_radius_m() - 0.05)
            << kind_name(k) << " seed " << seed << " at " << up << " m";
      }
    }
  }
}

TEST(Environments, RayHitsKnownShapesAtTheRightDistance) {
  float t;
  V3 n;
  const V3 o(0, 0, -1), north(1, 0, 0);
  ASSERT_TRUE(intersect(make(Shape::kCylinder, V3(5, 0, -10), V3(5, 0, 1), 0.5f), o, north, 0, 100, t, n));
  EXPECT_NEAR(t, 4.5f, 1e-5f);
  EXPECT_NEAR(n.x(), -1.0f, 1e-5f);
  // Over the top of the same cylinder: no hit; straight down onto its top cap: hit.
  EXPECT_FALSE(intersect(make(Shape::kCylinder, V3(5, 0, -10), V3(5, 0, 1), 0.5f), V3(0, 0, -11), north, 0, 100, t, n));
  ASSERT_TRUE(intersect(make(Shape::kCylinder, V3(5, 0, -10), V3(5, 0, 1), 0.5f), V3(5, 0.2f, -13), V3(0, 0, 1), 0, 100, t, n));
  EXPECT_NEAR(t, 3.0f, 1e-5f);
  EXPECT_NEAR(n.z(), -1.0f, 1e-5f);

  ASSERT_TRUE(intersect(make(Shape::kEllipsoid, V3(10, 0, -1), V3(10, 0, -1), 2.0f), o, north, 0, 100, t, n));
  EXPECT_NEAR(t, 8.0f, 1e-4f);
  // Flattened ellipsoid seen from above: vertical semi-axis = radius * squash.
  ASSERT_TRUE(intersect(make(Shape::kEllipsoid, V3(0, 0, 0), V3(0, 0, 0), 2.0f, 0.5f), V3(0, 0, -5), V3(0, 0, 1), 0, 100, t, n));
  EXPECT_NEAR(t, 4.0f, 1e-4f);

  // Cone: base radius 2 at depth 0, apex at depth -4; at depth -2 the radius is 1.
  ASSERT_TRUE(intersect(make(Shape::kCone, V3(0, 0, 0), V3(0, 0, -4), 2.0f), V3(-10, 0, -2), north, 0, 100, t, n));
  EXPECT_NEAR(t, 9.0f, 1e-4f);
  EXPECT_LT(n.z(), 0.0f);   // the flank faces up
  EXPECT_FALSE(intersect(make(Shape::kCone, V3(0, 0, 0), V3(0, 0, -4), 2.0f), V3(-10, 0, -4.5f), north, 0, 100, t, n));

  ASSERT_TRUE(intersect(make(Shape::kCapsule, V3(5, -3, -1), V3(5, 3, -1), 0.5f), o, north, 0, 100, t, n));
  EXPECT_NEAR(t, 4.5f, 1e-4f);
  // Far away (float cancellation would break a naive formula): still hit at the right place.
  ASSERT_TRUE(intersect(make(Shape::kCapsule, V3(150, -17, -30), V3(150, 0, -30), 0.45f), V3(0, -8, -30), north, 0, 1000, t, n));
  EXPECT_NEAR(t, 149.55f, 2e-3f);
  // Beyond t_max: no hit.
  EXPECT_FALSE(intersect(make(Shape::kCapsule, V3(5, -3, -1), V3(5, 3, -1), 0.5f), o, north, 0, 4.0f, t, n));
}

TEST(Environments, DistanceToKnownShapes) {
  EXPECT_NEAR(distance(make(Shape::kCylinder, V3(0, 0, -10), V3(0, 0, 0), 0.5f), V3(2.5f, 0, -3)), 2.0f, 1e-5f);
  EXPECT_NEAR(distance(make(Shape::kCylinder, V3(0, 0, -10), V3(0, 0, 0), 0.5f), V3(0, 0, -13)), 3.0f, 1e-5f);
  EXPECT_LT(distance(make(Shape::kCylinder, V3(0, 0, -10), V3(0, 0, 0), 0.5f), V3(0.1f, 0, -3)), 0.0f);
  EXPECT_NEAR(distance(make(Shape::kEllipsoid, V3(0, 0, 0), V3(0, 0, 0), 1.0f), V3(0, 3, 0)), 2.0f, 1e-5f);
  EXPECT_NEAR(distance(make(Shape::kCone, V3(0, 0, 0), V3(0, 0, -4), 2.0f), V3(0, 0, -5)), 1.0f, 1e-5f);
  EXPECT_NEAR(distance(make(Shape::kCone, V3(0, 0, 0), V3(0, 0, -4), 2.0f), V3(0, 0, 1.5f)), 1.5f, 1e-5f);
  EXPECT_NEAR(distance(make(Shape::kCapsule, V3(0, -3, 0), V3(0, 3, 0), 0.5f), V3(0, 5, 0)), 1.5f, 1e-5f);
}

TEST(Environments, GridRaycastMatchesBruteForce) {
  for (Kind k : {Kind::kForest, Kind::kMountain, Kind::kPlain, Kind::kHillForest}) {
    const Environment w = Environment::generate(k, 7);
    uint64_t s = 12345;
    auto u = [&] { s = s * 6364136223846793005ull + 1442695040888963407ull; return static_cast<float>(s >> 40) / 16777216.0f; };
    int hits = 0;
    for (int i = 0; i < 200; ++i) {
      const float n = (u() - 0.5f) * 80, e = (u() - 0.5f) * 80;
      const V3 o(n, e, static_cast<float>(-w.ground_height(n, e)) - 0.5f - 4 * u());
      const float az = u() * 6.2831853f, el = (u() - 0.6f) * 1.2f;
      const V3 d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), -std::sin(el));
      Hit h;
      float tb;
      int kb = -1;
      const bool g = w.raycast_obstacles(o, d, 60.0f, h);
      const bool b = brute_raycast(w, o, d, 60.0f, tb, kb);
      ASSERT_EQ(g, b) << kind_name(k) << " ray " << i;
      if (g) {
        ++hits;
        EXPECT_NEAR(h.t, tb, 1e-4f);
        EXPECT_NEAR(h.normal.norm(), 1.0f, 1e-4f);
      }
    }
    if (k == Kind::kForest) { EXPECT_GT(hits, 75); }
  }
}

TEST(Environments, TrunkSeenFromAMetreAwayIsHitAtItsSurface) {
  const Environment w = Environment::generate(Kind::kForest, 3);
  int checked = 0;
  for (std::size_t i = 0; i < w.primitives().size() && checked < 20; ++i) {
    const Primitive& p = w.primitives()[i];
    if (p.role != Role::kTrunk || std::fabs(p.a.x()) > 40 || std::fabs(p.a.y()) > 40) continue;
    const float g = static_cast<float>(w.ground_height(p.a.x(), p.a.y()));
    const V3 o(p.a.x() - (p.radius + 1.0f), p.a.y(), -(g + 3.0f));
    Hit h;
    ASSERT_TRUE(w.raycast(o, V3(1, 0, 0), 30.0f, h));
    EXPECT_EQ(h.primitive, static_cast<int>(i));
    EXPECT_NEAR(h.t, 1.0f, 1e-3f);
    EXPECT_EQ(h.material, Material::kBark);
    ++checked;
  }
  EXPECT_EQ(checked, 20);
}

TEST(Environments, ClearanceMatchesBruteForceDistance) {
  const Environment w = Environment::generate(Kind::kForest, 5);
  for (int i = 0; i < 200; ++i) {
    const double n = -30 + 0.31 * i, e = 20 * std::sin(0.7 * i);
    const Eigen::Vector3d p(n, e, -w.ground_height(n, e) - 0.3 - 0.02 * i);
    float best = 1e9f;
    for (const Primitive& q : w.primitives()) best = std::min(best, distance(q, p.cast<float>()));
    const double c = w.clearance(p, 6.0);
    if (best < 6.0f) {
      EXPECT_NEAR(c, best, 1e-4) << i;
    } else {
      EXPECT_EQ(c, 6.0);
    }
  }
}

TEST(Environments, GroundRaycastLandsOnTheHeightField) {
  for (Kind k : {Kind::kForest, Kind::kMountain, Kind::kPlain, Kind::kHillForest}) {
    const Environment w = Environment::generate(k, 9);
    for (int i = 0; i < 60; ++i) {
      const float n = -40.0f + 1.3f * static_cast<float>(i), e = 10.0f * std::sin(0.4f * static_cast<float>(i));
      const V3 o(n, e, static_cast<float>(-w.ground_height(n, e)) - 2.0f);
      const float az = 0.37f * static_cast<float>(i);
      const V3 d = V3(std::cos(az), std::sin(az), 0.25f + 0.01f * static_cast<float>(i)).normalized();
      Hit h;
      ASSERT_TRUE(w.raycast_ground(o, d, 500.0f, h)) << kind_name(k) << " ray " << i;
      EXPECT_NEAR(-h.point.z(), w.ground_height(h.point.x(), h.point.y()), 0.03) << kind_name(k) << " ray " << i;
      EXPECT_LT(h.normal.z(), 0.0f);
    }
    // Straight down from 10 m: the distance is the height above ground.
    Hit h;
    ASSERT_TRUE(w.raycast_ground(V3(3, 4, static_cast<float>(-w.ground_height(3, 4)) - 10.0f), V3(0, 0, 1), 100.0f, h));
    EXPECT_NEAR(h.t, 10.0f, 0.01f);
    // Looking up never hits the ground.
    EXPECT_FALSE(w.raycast_ground(V3(3, 4, static_cast<float>(-w.ground_height(3, 4)) - 1.0f), V3(0.6f, 0, -0.8f), 500.0f, h));
  }
}

TEST(Environments, DepthBoxSeesATrunkAheadAndNothingInTheOpen) {
  const Environment w = Environment::generate(Kind::kForest, 3);
  const Primitive* trunk = nullptr;
  for (const Primitive& p : w.primitives()) {
    if (p.role == Role::kTrunk && p.radius > 0.3f && std::fabs(p.a.x()) < 30 && std::fabs(p.a.y()) < 30) { trunk = &p; break; }
  }
  ASSERT_NE(trunk, nullptr);
  const double g = w.ground_height(trunk->a.x(), trunk->a.y());
  const Eigen::Vector3d p(trunk->a.x() - trunk->radius - 1.2, trunk->a.y(), -(g + 3.0));
  const Eigen::Quaterniond facing_north = Eigen::Quaterniond::Identity();
  Hit seen;
  EXPECT_NEAR(w.depth_box_distance(p, facing_north, DepthBox{}, &seen), 1.2, 0.05);
  EXPECT_STREQ(w.hit_name(seen), "trunk");
  // Nose down 60 degrees, 1 m above the spawn's ground: the box sees the ground.
  const Eigen::Vector3d low = w.spawn_ned() - Eigen::Vector3d(0, 0, 1.0);
  const Eigen::Quaterniond nose_down(Eigen::AngleAxisd(-60.0 * 3.14159265358979 / 180.0, Eigen::Vector3d::UnitY()));
  EXPECT_LT(w.depth_box_distance(low, nose_down, DepthBox{}, &seen), 2.0);
  EXPECT_STREQ(w.hit_name(seen), "ground");
  const Eigen::Vector3d spawn = w.spawn_ned() - Eigen::Vector3d(0, 0, 2.0);
  for (double yaw = 0; yaw < 6.2; yaw += 0.5) {
    const Eigen::Quaterniond q(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
    EXPECT_DOUBLE_EQ(w.depth_box_distance(spawn, q, DepthBox{2.0, 0.4, 0.25}), 2.0) << yaw;
  }
}

TEST(Environments, CollisionCylindersCoverGroundObstaclesButNotCrowns) {
  const Environment w = Environment::generate(Kind::kForest, 2);
  const Census c = w.census();
  const std::vector<Cylinder> cyl = w.collision_cylinders();
  EXPECT_GE(static_cast<int>(cyl.size()), c.trunks + c.bushes + c.logs * 2);
  for (const Cylinder& k : cyl) {
    EXPECT_GT(k.radius_m, 0.0);
    EXPECT_GT(k.height_m, -2.0);   // a bush in a hollow may top out below the datum
    EXPECT_LT(k.height_m, 30.0);
  }
  World world = w.to_world();
  // World::check sees a vehicle that touches a trunk, and nothing at the spawn point.
  RigidState s;
  s.position_ned = w.spawn_ned() - Eigen::Vector3d(0, 0, 2);
  EXPECT_FALSE(world.check(s).has_value());
  for (const Primitive& p : w.primitives()) {
    if (p.role != Role::kTrunk) continue;
    s.time_us = 1000;
    s.position_ned = Eigen::Vector3d(p.a.x() + p.radius + 0.2, p.a.y(), -(w.ground_height(p.a.x(), p.a.y()) + 2.0));
    const auto ev = world.check(s);
    ASSERT_TRUE(ev.has_value());
    EXPECT_GE(ev->obstacle, 0);
    break;
  }
  EXPECT_GT(world.clearance(Eigen::Vector3d(0, 0, -2)), w.spawn_clear_radius_m() - World::kVehicleRadiusM - 0.05);
  // Every trunk is there with its radius.
  int trunks = 0;
  for (const Primitive& p : w.primitives()) {
    if (p.role != Role::kTrunk) continue;
    for (const Cylinder& k : cyl) {
      if (k.north_m == p.a.x() && k.east_m == p.a.y() && k.radius_m == p.radius) { ++trunks; break; }
    }
  }
  EXPECT_EQ(trunks, c.trunks);
}

}  // namespace
}  // namespace canopy::sitl::env
