// sitl/environments: procedural outdoor worlds generated from a seed (dense forest, the same
// forest on a hillside, the forest with an understorey, snowy mountain, plain field): obstacle
// primitives, a height-field ground, a square geofence, and the queries the camera, the expert
// pilot and the safety check need (ground height, clearance, ray casts). Host-only.
// Deterministic for (kind, seed); const after generation (thread-safe reads); queries never
// allocate.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "sitl/world/world.hpp"

namespace canopy::sitl::env {

// kHillForest is the dense forest (same trees, undergrowth, logs, look) on a hillside with
// ridges and steep banks: a second training-domain world whose ground rises into view, which
// the flat forest never shows. kUnderstorey is the flat forest with young broadleaf trees
// whose crowns fill flight height (about 0.8-3.5 m up), where the forest itself has only bare
// trunks: a third training-domain world, of leaves in the vehicle's path. No cones, no pine
// material, no snow: the mountain stays unseen. Appended last so the other kinds keep their values.
enum class Kind : uint8_t { kForest, kMountain, kPlain, kHillForest, kUnderstorey };
inline constexpr int kKindCount = 5;

// The firmware geofence (auto_fence) the SITL tools give an autonomous flight: a circle round
// the arming point, this much inside the world's square fence (canopy fly/run --autonomous,
// canopy-evaluate --fw-fence 10, the table with Canopy's safety features).
inline constexpr double kFirmwareFenceMarginM = 10.0;

// "forest" | "mountain" | "plain" | "hill-forest" | "understorey" -> Kind; anything else -> nullopt.
std::optional<Kind> parse_kind(std::string_view name);
const char* kind_name(Kind kind);
// The names parse_kind takes, for error messages.
inline constexpr const char* kKindNames = "forest, hill-forest, understorey, mountain or plain";

// A world to fly, written KIND or KIND@SCALE: for the forest kinds, SCALE multiplies the
// training forest's stem density (trunks per m^2; "forest@2" has twice as many trunks, spaced
// by the same gap while they fit). The evaluation's difficulty sweep.
struct Spec {
  Kind kind = Kind::kForest;
  double density = 1.0;
};
inline constexpr double kMinDensityScale = 0.1;
inline constexpr double kMaxDensityScale = 4.0;
// nullopt with `error` naming the problem (an unknown kind, a scale on a kind without trunks,
// a scale outside [kMinDensityScale, kMaxDensityScale]).
std::optional<Spec> parse_spec(std::string_view text, std::string* error = nullptr);

enum class Shape : uint8_t {
  kCylinder,   // vertical: axis at (a.n, a.e), from depth a.z (top) to b.z (bottom), radius
  kEllipsoid,  // centre a, horizontal semi-axes radius, vertical semi-axis radius * squash
  kCone,       // vertical: base centre a (radius `radius`), apex b straight above it
  kCapsule,    // segment a-b, radius
};

enum class Material : uint8_t {
  kBark, kFoliage, kPine, kBush, kRock, kMetal, kWood,        // primitives
  kLitter, kGrass, kSnow, kStone,                            // ground
};
inline constexpr int kMaterialCount = 11;

enum class Role : uint8_t { kTrunk, kCrown, kBush, kRock, kLog, kPine, kPole, kTurbine, kSapling };
const char* to_string(Role r);   // "trunk", "crown", ...

// One obstacle. Points are NED metres (z = down, so a top is a smaller z than a bottom).
struct Primitive {
  Shape shape = Shape::kCylinder;
  Material material = Material::kBark;
  Role role = Role::kTrunk;
  Eigen::Vector3f a{0, 0, 0};
  Eigen::Vector3f b{0, 0, 0};
  float radius = 0.3f;
  float squash = 1.0f;           // ellipsoid only
  // Derived at generation: horizontal bounding circle (centre, radius) and depth range.
  float bound_n = 0, bound_e = 0, bound_r = 0, top_z = 0, bottom_z = 0;
};

struct Hit {
  float t = 0;                            // distance along the (unit) ray, m
  Eigen::Vector3f point{0, 0, 0};         // NED
  Eigen::Vector3f normal{0, 0, -1};       // unit, outward
  Material material = Material::kLitter;
  int32_t primitive = -1;                 // index into primitives(), -1 = ground
};

// Counts by role, for tests and docs.
struct Census {
  int trunks = 0, crowns = 0, bushes = 0, rocks = 0, logs = 0, pines = 0, poles = 0, turbines = 0;
  int saplings = 0;   // young trees of the understorey (one per stem)
};

// Forward "depth box" for the safety check: a bundle of rays along body +X spanning a box of
// the given half width/height (m) in front of the vehicle.
struct DepthBox {
  double length_m = 2.0;
  double half_width_m = 0.4;
  double half_height_m = 0.25;
};

class Environment {
 public:
  // Builds the world. Every random choice comes from `seed`; equal arguments give equal worlds.
  static Environment generate(Kind kind, uint64_t seed, double density = 1.0);
  static Environment generate(const Spec& spec, uint64_t seed) { return generate(spec.kind, seed, spec.density); }

  Kind kind() const { return kind_; }
  uint64_t seed() const { return seed_; }
  const std::vector<Primitive>& primitives() const { return prims_; }
  Census census() const;

  // Square geofence centred on the spawn point (0, 0): |n|, |e| <= fence_half_size_m().
  double fence_half_size_m() const { return fence_; }
  bool inside_fence(double north_m, double east_m) const;
  // Spawn point (ground level at N 0 E 0) and the radius kept free of obstacles around it.
  Eigen::Vector3d spawn_ned() const;
  double spawn_clear_radius_m() const { return spawn_clear_; }
  // Base height of the canopy (lowest crown bottom above local ground); +inf without canopy.
  double canopy_base_agl_m() const { return canopy_base_agl_; }

  // Ground surface height above the datum at (n, e), metres up (the ground is at D = -h).
  double ground_height(double north_m, double east_m) const;
  Material ground_material(double north_m, double east_m) const;
  // An upper bound of the ground height over the square of half size radius_m around (n, e)
  // (the maximum of the height-field blocks it overlaps).
  double max_ground_height(double north_m, double east_m, double radius_m) const;
  // Spacing of the height-field samples (m); the ground is bilinear between them.
  double height_field_step_m() const { return hf_step_; }
  // The lowest ground height anywhere (the height field's minimum).
  double min_ground_height() const { return hf_min_; }
  // Distance from p (NED) to the nearest obstacle surface (negative inside), searching at most
  // max_m around p; returns max_m when nothing is that close. The ground is not an obstacle here.
  double clearance(const Eigen::Vector3d& p_ned, double max_m = 10.0) const;
  // Index of the obstacle nearest to p within max_m, -1 if none.
  int nearest_obstacle(const Eigen::Vector3d& p_ned, double max_m = 10.0) const;

  // Nearest intersection of the ray o + t*dir (dir unit length), 0 < t <= t_max, with the
  // obstacles or the ground. Returns false when nothing is hit. Cost: grid walk + exact
  // height-field cell walk (bilinear patches solved); no allocation.
  bool raycast(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float t_max,
               Hit& hit) const;
  // Same against the obstacles only (no ground).
  bool raycast_obstacles(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float t_max,
                         Hit& hit) const;
  // Ground only.
  bool raycast_ground(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float t_max,
                      Hit& hit) const;

  // Shortest ray distance to anything (obstacle or ground) inside the forward depth box of a
  // vehicle at p with attitude q (body to world); box.length_m when the box is free. With
  // `nearest`, the hit at that distance (primitive -1: the ground; untouched when free).
  double depth_box_distance(const Eigen::Vector3d& p_ned, const Eigen::Quaterniond& q,
                            const DepthBox& box, Hit* nearest = nullptr) const;
  // What a hit is: "ground" or its primitive's role.
  const char* hit_name(const Hit& h) const;

  // Collision geometry for sitl/world: every primitive that stands on the ground (trunks,
  // poles, turbine towers, pine trunks, rocks, bushes, logs, saplings' stems and crowns) as a
  // vertical Cylinder with its horizontal bounding radius; height_m is the top's altitude above
  // the datum D = 0, which is what World::check compares the vehicle's altitude (-D) with (World
  // assumes flat ground at D = 0). Crowns and turbine blades (overhead) are left out because a
  // sitl::Cylinder always reaches down to the ground.
  std::vector<Cylinder> collision_cylinders() const;
  World to_world() const { return World(collision_cylinders()); }

 private:
  Environment() = default;
  void finish();                 // bounds, grid, height field Lipschitz constant
  float height_at(float n, float e) const;
  void add(const Primitive& p);

  Kind kind_ = Kind::kForest;
  uint64_t seed_ = 0;
  double fence_ = 50.0;
  double spawn_clear_ = 3.0;
  double canopy_base_agl_ = 1e30;
  std::vector<Primitive> prims_;

  // Height field: samples every hf_step_ m over [hf_origin_, hf_origin_ + (hf_n_-1)*step]^2.
  std::vector<float> hf_;
  int hf_n_ = 0;
  float hf_origin_ = 0, hf_step_ = 1, hf_lipschitz_ = 0, hf_max_ = 0, hf_min_ = 0;
  // Max height per block of kBlock x kBlock height-field cells: rays passing above a block's
  // maximum skip it in one step.
  static constexpr int kBlock = 8;
  std::vector<float> blk_max_;
  std::vector<float> blk_lip_;   // Lipschitz bound (max slope) inside each block
  int blk_n_ = 0;
  std::vector<float> cell_max_;  // highest corner of each height-field cell, (hf_n_-1)^2
  bool cell_hit(int i, int j, const Eigen::Vector3f& o, const Eigen::Vector3f& d, float ta, float tb,
                float& t_hit) const;

  // Uniform 2-D grid over the horizontal plane: cell -> primitive indices (CSR).
  std::vector<uint32_t> cell_start_;
  struct CellItem {
    float top_z = 0, bottom_z = 0;   // the primitive's depth range, for culling rays passing over/under
    float bound_n = 0, bound_e = 0, bound_r = 0;   // its horizontal bounding circle
    uint32_t index = 0;
  };
  std::vector<CellItem> cell_items_;
  // Blocks of obs_blk_cells_^2 grid cells: rays skip blocks with no primitive reaching their
  // depth range (sparse worlds; 1 = no coarse level).
  int obs_blk_cells_ = 1;
  struct ObsBlock {
    float top_z, bottom_z;   // depth range spanned by the block's items
    uint32_t count;
  };
  std::vector<ObsBlock> obs_blk_;
  int obs_blk_n_ = 0;
  int grid_n_ = 0;
  float grid_origin_ = 0, grid_cell_ = 2, min_top_z_ = 0;
};

// Ray / shape intersection and distance, exposed for tests: t of the entering hit with
// t_min < t <= t_max (and the outward normal), or false.
bool intersect(const Primitive& p, const Eigen::Vector3f& o, const Eigen::Vector3f& d,
               float t_min, float t_max, float& t, Eigen::Vector3f& normal);
float distance(const Primitive& p, const Eigen::Vector3f& q);

}  // namespace canopy::sitl::env
