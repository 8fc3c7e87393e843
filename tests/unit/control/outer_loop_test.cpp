// Velocity/Position/Altitude controllers on point-mass plants.
#include "firmware/control/control.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace cc = canopy::control;
namespace cm = canopy::math;
using V = cm::Vec3<float>;

namespace {
constexpr float kG = 9.80665f;
constexpr uint32_t kDt = 10000;  // 100 Hz

// Point mass driven by thrust along -body z: a = R(-z) * thrust/hover * g + g_down.
V accel_of(const cc::AttitudeSetpoint& sp, float hover) {
  const V z = sp.q * V(0, 0, 1);
  return -z * (sp.thrust / hover * kG) + V(0, 0, kG);
}
}  // namespace

TEST(VelocityController, HoverAtZeroErrorIsLevelAtHoverThrust) {
  cc::VelocityController vc;
  vc.reset();
  const auto sp = vc.update(V::Zero(), V::Zero(), 0.3f, kDt);
  EXPECT_NEAR(sp.thrust, 0.6f, 1e-5f);
  const auto e = cm::euler_from_quat(sp.q);
  EXPECT_NEAR(e.roll, 0.0f, 1e-5f);
  EXPECT_NEAR(e.pitch, 0.0f, 1e-5f);
  EXPECT_NEAR(e.yaw, 0.3f, 1e-5f);
  EXPECT_FALSE(sp.thrust_saturated);
}

TEST(VelocityController, ForwardDemandPitchesNoseDown) {
  cc::VelocityController vc;
  vc.reset();
  const auto sp = vc.update(V(1.0f, 0, 0), V::Zero(), 0.0f, kDt);
  EXPECT_LT(cm::euler_from_quat(sp.q).pitch, -0.05f);  // nose down to accelerate north
  const auto sp2 = vc.update(V(0, 1.0f, 0), V::Zero(), 0.0f, kDt);
  EXPECT_GT(cm::euler_from_quat(sp2.q).roll, 0.05f);   // right wing down to go east
}

TEST(VelocityController, TiltLimited) {
  cc::VelocityController vc;
  vc.reset();
  const auto sp = vc.update(V(50.0f, 0, 0), V::Zero(), 0.0f, kDt);
  const V z = sp.q * V(0, 0, 1);
  EXPECT_LE(std::acos(z.z()), 0.7854f + 1e-3f);
  EXPECT_TRUE(sp.thrust_saturated);
  EXPECT_LE(sp.thrust, 0.9f + 1e-6f);
}

TEST(PositionController, SpeedLimitRespected) {
  cc::PositionController pc;
  const V v = pc.velocity_setpoint(V(100.0f, 100.0f, -50.0f), V::Zero());
  EXPECT_NEAR(v.head<2>().norm(), 2.0f, 1e-4f);
  EXPECT_NEAR(v.z(), -1.0f, 1e-6f);  // climb limited to 1 m/s
  const V d = pc.velocity_setpoint(V(0, 0, 50.0f), V::Zero());
  EXPECT_NEAR(d.z(), 0.7f, 1e-6f);   // descent limited to 0.7 m/s
}

TEST(PositionController, ConvergesOnPointMassWithWrongHoverThrust) {
  // The plant hovers at 0.65 while the controller assumes 0.6: the integrator must fix it.
  cc::PositionController pc;
  pc.reset();
  V p(0, 0, -1.0f), v = V::Zero();
  const V target(3.0f, -2.0f, -2.5f);
  float max_speed = 0.0f;
  for (int i = 0; i < 3000; ++i) {
    const auto sp = pc.update(target, p, v, 0.0f, kDt);
    const V a = accel_of(sp, 0.65f);
    v += a * 0.01f;
    p += v * 0.01f;
    max_speed = std::max(max_speed, v.head<2>().norm());
  }
  EXPECT_LT((p - target).norm(), 0.05f);
  EXPECT_LT(max_speed, 2.0f * 1.2f);
}

TEST(AltitudeController, HoldsAltitudeAgainstThrustError) {
  cc::AltitudeController alt;
  alt.reset();
  float h = 0.5f, vz = 0.0f;  // up positive
  float max_h = 0.0f;
  for (int i = 0; i < 2000; ++i) {
    const float t = alt.update(2.0f, h, vz, 1.0f, kDt);
    const float a = t / 0.65f * kG - kG;  // plant hovers at 0.65
    vz += a * 0.01f;
    h += vz * 0.01f;
    max_h = std::max(max_h, h);
  }
  EXPECT_NEAR(h, 2.0f, 0.02f);
  EXPECT_LT(max_h, 2.3f);
}

TEST(AltitudeController, TiltCompensatesThrust) {
  cc::AltitudeController alt;
  alt.reset();
  const float level = alt.update(1.0f, 1.0f, 0.0f, 1.0f, kDt);
  alt.reset();
  const float tilted = alt.update(1.0f, 1.0f, 0.0f, std::cos(0.5f), kDt);
  EXPECT_NEAR(tilted, level / std::cos(0.5f), 1e-4f);
}

TEST(AltitudeController, RejectsNonFiniteAndBadConfig) {
  cc::AltitudeController alt;
  alt.reset();
  const float t = alt.update(1.0f, 1.0f, 0.0f, 1.0f, kDt);
  EXPECT_EQ(alt.update(NAN, 1.0f, 0.0f, 1.0f, kDt), t);
  EXPECT_EQ(alt.rejected().value, 1u);
  cc::AltitudeControllerConfig c;
  c.thrust_min = 0.95f;
  EXPECT_EQ(alt.configure(c).error(), cc::ConfigError::kBadRange);
}

// A plant that needs collective 0.86 (thrust/weight 1.17) against a configured hover of 0.6:
// the vertical integrator is not clamped below what it takes, so the height is reached and
// held, by the altitude and by the velocity controller alike.
TEST(AltitudeController, ReachesTheCollectiveAHeavyAirframeNeeds) {
  cc::AltitudeController alt;
  alt.reset();
  float h = 1.0f, vz = 0.0f;
  for (int i = 0; i < 3000; ++i) {
    const float t = alt.update(2.0f, h, vz, 1.0f, kDt);
    vz += (t / 0.86f * kG - kG) * 0.01f;
    h += vz * 0.01f;
  }
  EXPECT_NEAR(h, 2.0f, 0.02f);
  EXPECT_GT(alt.integrator(), 3.0f);   // beyond the 3 m/s^2 it used to stop at
}

TEST(VelocityController, ReachesTheCollectiveAHeavyAirframeNeeds) {
  cc::VelocityController vc;
  vc.reset();
  float vz = 0.0f;   // NED
  for (int i = 0; i < 3000; ++i) {
    const auto sp = vc.update(V::Zero(), V(0, 0, vz), 0.0f, kDt);
    vz += accel_of(sp, 0.86f).z() * 0.01f;
  }
  EXPECT_NEAR(vz, 0.0f, 0.01f);
}

TEST(AltitudeController, ANewHoverEstimateKeepsTheCollective) {
  cc::AltitudeController alt;
  alt.reset();
  for (int i = 0; i < 100; ++i) (void)alt.update(2.0f, 1.0f, 0.0f, 1.0f, kDt);   // builds an integrator
  const float before = alt.update(2.0f, 2.0f, 0.0f, 1.0f, kDt);
  ASSERT_TRUE(alt.set_hover_thrust(0.8f));
  // The same instant with the new estimate: no jump (the integrator took up the difference).
  EXPECT_NEAR(alt.update(2.0f, 2.0f, 0.0f, 1.0f, kDt), before, 1e-3f);
  EXPECT_FALSE(alt.set_hover_thrust(0.0f));
  EXPECT_FALSE(alt.set_hover_thrust(NAN));
  EXPECT_FALSE(alt.set_hover_thrust(1.5f));
}

TEST(VelocityController, TakeoffRampRaisesTheCollectiveOnTheGroundOnlyWhenAskedToClimb) {
  cc::VelocityController vc;
  vc.reset();
  vc.set_landed(true);
  const V climb(0, 0, -1.0f);
  const float start = vc.update(climb, V::Zero(), 0.0f, kDt).thrust;
  for (int i = 0; i < 100; ++i) (void)vc.update(climb, V::Zero(), 0.0f, kDt);
  EXPECT_NEAR(vc.update(climb, V::Zero(), 0.0f, kDt).thrust, start, 1e-5f);   // no ramp asked
  vc.set_takeoff_ramp(true);
  for (int i = 0; i < 100; ++i) (void)vc.update(climb, V::Zero(), 0.0f, kDt);   // 1 s
  const float ramped = vc.update(climb, V::Zero(), 0.0f, kDt).thrust;
  EXPECT_GT(ramped, start + 0.05f);
  EXPECT_FLOAT_EQ(vc.integrator().x(), 0.0f);   // the vertical axis only
  // Asked to descend on the ground: the ramp does not wind down below rest.
  for (int i = 0; i < 100; ++i) (void)vc.update(V(0, 0, 1.0f), V::Zero(), 0.0f, kDt);
  EXPECT_NEAR(vc.update(climb, V::Zero(), 0.0f, kDt).thrust, ramped, 0.02f);
}
