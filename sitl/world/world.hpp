// sitl/world: the geometry the simulator knows (the ground plane z = 0 and vertical cylinders
// for trunks) and collision detection with the vehicle, reported as events with time and place.
// Host-only; pure functions of the state passed in.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "sitl/airframe/airframe.hpp"

namespace canopy::sitl {

struct Cylinder {
  double north_m = 0.0;
  double east_m = 0.0;
  double radius_m = 0.3;
  double height_m = 15.0;   // from the ground up
};

struct CollisionEvent {
  uint64_t time_us = 0;
  Eigen::Vector3d position_ned{0, 0, 0};   // vehicle centre at first contact
  int obstacle = -1;                       // index into World::trunks(), -1: hard ground impact
  double speed_m_s = 0.0;                  // vehicle speed at contact
  std::string describe() const;            // "t=12.345 s trunk 2 at N 5.70 E 1.96 D -1.50, 1.2 m/s"
};

class World {
 public:
  static constexpr double kVehicleRadiusM = 0.34;      // arm + propeller radius
  static constexpr double kHardLandingMS = 2.0;        // faster ground contact is a crash

  World() = default;
  explicit World(std::vector<Cylinder> trunks) : trunks_(std::move(trunks)) {}
  // A few trunks around the take-off point (none within 3 m of it).
  static World default_forest();

  const std::vector<Cylinder>& trunks() const { return trunks_; }
  // Checks the state of one step; returns an event when a contact begins (entering, not
  // staying). Keeps per-obstacle contact flags.
  std::optional<CollisionEvent> check(const RigidState& s);
  // Off: check() reports only hard ground impacts; the caller tests obstacle contacts with a
  // finer geometry (the simulator uses the environment's exact shapes) and record()s them.
  void set_cylinder_contacts(bool on) { cylinder_contacts_ = on; }
  // Adds an event found by the caller.
  void record(const CollisionEvent& e) { events_.push_back(e); }
  // Horizontal clearance to the nearest trunk surface, minus the vehicle radius (m).
  double clearance(const Eigen::Vector3d& p) const;
  const std::vector<CollisionEvent>& events() const { return events_; }

 private:
  std::vector<Cylinder> trunks_;
  std::vector<bool> touching_;
  bool was_on_ground_ = true;
  bool cylinder_contacts_ = true;
  std::vector<CollisionEvent> events_;
};

}  // namespace canopy::sitl
