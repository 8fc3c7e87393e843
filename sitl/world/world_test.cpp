#include <gtest/gtest.h>

#include "sitl/world/world.hpp"

namespace canopy::sitl {
namespace {

RigidState at(double n, double e, double d, uint64_t t, double vn = 1.0) {
  RigidState s;
  s.position_ned = {n, e, d};
  s.velocity_ned = {vn, 0, 0};
  s.time_us = t;
  return s;
}

TEST(World, EnteringATrunkReportsOneEventWithTimeAndPlace) {
  World w({{5.0, 0.0, 0.3, 10.0}});
  EXPECT_FALSE(w.check(at(3.0, 0.0, -1.0, 1000)));
  const auto ev = w.check(at(4.5, 0.0, -1.0, 2000));
  ASSERT_TRUE(ev);
  EXPECT_EQ(ev->obstacle, 0);
  EXPECT_EQ(ev->time_us, 2000u);
  EXPECT_DOUBLE_EQ(ev->position_ned.x(), 4.5);
  EXPECT_FALSE(w.check(at(4.6, 0.0, -1.0, 3000))) << "staying in contact is not a new event";
  EXPECT_FALSE(w.check(at(3.0, 0.0, -1.0, 4000)));
  EXPECT_TRUE(w.check(at(4.5, 0.0, -1.0, 5000))) << "a second contact is a new event";
  EXPECT_EQ(w.events().size(), 2u);
  EXPECT_NE(w.events()[0].describe().find("trunk 0"), std::string::npos);
}

TEST(World, FlyingAboveATrunkIsNoCollision) {
  World w({{5.0, 0.0, 0.3, 10.0}});
  EXPECT_FALSE(w.check(at(5.0, 0.0, -11.0, 1000)));
}

TEST(World, HardGroundImpactIsAnEventSoftLandingIsNot) {
  World w;
  RigidState air = at(0, 0, -1, 1000, 0.0);
  air.on_ground = false;
  EXPECT_FALSE(w.check(air));
  RigidState soft = at(0, 0, -0.06, 2000, 0.5);
  soft.on_ground = true;
  EXPECT_FALSE(w.check(soft));
  air.time_us = 3000;
  w.check(air);
  RigidState hard = at(0, 0, -0.06, 4000, 4.0);
  hard.on_ground = true;
  const auto ev = w.check(hard);
  ASSERT_TRUE(ev);
  EXPECT_EQ(ev->obstacle, -1);
}

TEST(World, DefaultForestLeavesTakeOffPointClear) {
  const World w = World::default_forest();
  EXPECT_GE(w.trunks().size(), 3u);
  EXPECT_GT(w.clearance({0, 0, 0}), 3.0 - World::kVehicleRadiusM);
}

}  // namespace
}  // namespace canopy::sitl
