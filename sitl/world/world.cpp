// World geometry and collision events (see world.hpp).
#include "sitl/world/world.hpp"

#include <cmath>
#include <cstdio>
#include <limits>

namespace canopy::sitl {

std::string CollisionEvent::describe() const {
  char buf[160];
  if (obstacle >= 0) {
    std::snprintf(buf, sizeof buf, "t=%.3f s trunk %d at N %.2f E %.2f D %.2f, %.1f m/s",
                  static_cast<double>(time_us) * 1e-6, obstacle, position_ned.x(), position_ned.y(),
                  position_ned.z(), speed_m_s);
  } else {
    std::snprintf(buf, sizeof buf, "t=%.3f s hard ground impact at N %.2f E %.2f, %.1f m/s",
                  static_cast<double>(time_us) * 1e-6, position_ned.x(), position_ned.y(), speed_m_s);
  }
  return buf;
}

World World::default_forest() {
  return World({{6.0, 2.0, 0.30, 15.0}, {8.0, -3.0, 0.40, 15.0}, {12.0, 1.0, 0.35, 15.0},
                {-5.0, 4.0, 0.30, 15.0}, {3.0, -6.0, 0.25, 15.0}});
}

double World::clearance(const Eigen::Vector3d& p) const {
  double best = std::numeric_limits<double>::infinity();
  for (const Cylinder& c : trunks_) {
    const double d = std::hypot(p.x() - c.north_m, p.y() - c.east_m) - c.radius_m - kVehicleRadiusM;
    best = std::min(best, d);
  }
  return best;
}

std::optional<CollisionEvent> World::check(const RigidState& s) {
  if (touching_.size() != trunks_.size()) touching_.assign(trunks_.size(), false);
  std::optional<CollisionEvent> out;
  const Eigen::Vector3d& p = s.position_ned;
  for (std::size_t i = 0; cylinder_contacts_ && i < trunks_.size(); ++i) {
    const Cylinder& c = trunks_[i];
    const double horizontal = std::hypot(p.x() - c.north_m, p.y() - c.east_m);
    const bool inside = horizontal < c.radius_m + kVehicleRadiusM && -p.z() < c.height_m;
    if (inside && !touching_[i] && !out) {
      out = CollisionEvent{s.time_us, p, static_cast<int>(i), s.velocity_ned.norm()};
    }
    touching_[i] = inside;
  }
  if (s.on_ground && !was_on_ground_ && s.velocity_ned.norm() > kHardLandingMS && !out) {
    out = CollisionEvent{s.time_us, p, -1, s.velocity_ned.norm()};
  }
  was_on_ground_ = s.on_ground;
  if (out) events_.push_back(*out);
  return out;
}

}  // namespace canopy::sitl
