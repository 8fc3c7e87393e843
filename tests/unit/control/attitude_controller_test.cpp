// AttitudeController<T>: quaternion error to body rates, tilt priority, limits.
#include "firmware/control/control.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace cc = canopy::control;
namespace cm = canopy::math;
using V = cm::Vec3<float>;
using Q = cm::Quat<float>;

namespace {
float rad(float d) { return d * static_cast<float>(cm::kPi) / 180.0f; }
}

TEST(AttitudeController, ZeroErrorGivesZeroRates) {
  cc::AttitudeController<float> ac;
  const Q q = cm::quat_from_euler(0.2f, -0.1f, 1.0f);
  const V r = ac.update(q, q);
  EXPECT_LT(r.norm(), 1e-5f);
}

TEST(AttitudeController, SmallRollErrorGivesProportionalRollRate) {
  cc::AttitudeController<float> ac;
  const V r = ac.update(Q::Identity(), cm::quat_from_euler(rad(5.0f), 0.0f, 0.0f));
  EXPECT_NEAR(r.x(), 6.5f * rad(5.0f), 1e-3f);  // positive roll wanted -> positive roll rate
  EXPECT_NEAR(r.y(), 0.0f, 1e-5f);
  EXPECT_NEAR(r.z(), 0.0f, 1e-5f);
  const V p = ac.update(Q::Identity(), cm::quat_from_euler(0.0f, rad(-4.0f), 0.0f));
  EXPECT_NEAR(p.y(), -6.5f * rad(4.0f), 1e-3f);
}

TEST(AttitudeController, YawErrorUsesYawGain) {
  cc::AttitudeController<float> ac;
  const V r = ac.update(Q::Identity(), cm::quat_from_euler(0.0f, 0.0f, rad(10.0f)));
  // Small yaw error: overall gain is the yaw gain 2.8 (weight 2.8/6.5 times the roll gain).
  EXPECT_NEAR(r.z(), rad(10.0f) * 2.8f, 0.01f);
  EXPECT_NEAR(r.x(), 0.0f, 1e-5f);
}

TEST(AttitudeController, RateLimitsApplied) {
  cc::AttitudeController<float> ac;
  const V r = ac.update(Q::Identity(), cm::quat_from_euler(rad(90.0f), rad(-80.0f), 0.0f));
  EXPECT_LE(std::fabs(r.x()), 3.8397f + 1e-5f);
  EXPECT_LE(std::fabs(r.y()), 3.8397f + 1e-5f);
  EXPECT_FLOAT_EQ(std::fabs(r.x()), 3.8397f);
}

TEST(AttitudeController, TiltPrioritisedOverYaw) {
  // 20 deg tilt error together with a 150 deg yaw error (ideal inner loop). The body z axis
  // converges as fast as for a pure tilt error (roll gain 6.5), long before yaw does; and the
  // yaw part of the command is limited by the yaw gain, not the roll gain.
  cc::AttitudeController<float> ac;
  auto tilt_err = [](const Q& a, const Q& b) {
    const float d = (a * V(0, 0, 1)).dot(b * V(0, 0, 1));
    return std::acos(std::min(1.0f, d));
  };
  auto run = [&](const Q& sp, float* tilt_at_500ms, float* yaw_left) {
    Q q = Q::Identity();
    for (int i = 0; i < 500; ++i) {
      const V w = ac.update(q, sp) * 1e-3f;
      q = (q * Q(1.0f, 0.5f * w.x(), 0.5f * w.y(), 0.5f * w.z())).normalized();
    }
    *tilt_at_500ms = tilt_err(q, sp);
    *yaw_left = static_cast<float>(cm::angle_between(q, sp));
  };
  float tilt_pure = 0, yaw_pure = 0, tilt_mixed = 0, yaw_mixed = 0;
  run(cm::quat_from_euler(rad(20.0f), 0.0f, 0.0f), &tilt_pure, &yaw_pure);
  run(cm::quat_from_euler(rad(20.0f), 0.0f, rad(150.0f)), &tilt_mixed, &yaw_mixed);
  EXPECT_LT(tilt_pure, rad(1.5f));
  EXPECT_LT(tilt_mixed, rad(1.5f));
  EXPECT_GT(yaw_mixed, rad(10.0f));  // yaw still being corrected
  const V first = ac.update(Q::Identity(), cm::quat_from_euler(0.0f, 0.0f, rad(60.0f)));
  EXPECT_LT(std::fabs(first.z()), 0.5f * 6.5f * rad(60.0f));
}

TEST(AttitudeController, YawRateFeedForwardMapsToBody) {
  cc::AttitudeController<float> ac;
  const V r = ac.update(Q::Identity(), Q::Identity(), 0.5f);
  EXPECT_NEAR(r.z(), 0.5f, 1e-6f);
}

TEST(AttitudeController, NonFiniteInputGivesZeroRates) {
  cc::AttitudeController<float> ac;
  const V r = ac.update(Q(NAN, 0, 0, 0), Q::Identity());
  EXPECT_EQ(r, V::Zero());
  EXPECT_EQ(ac.rejected().value, 1u);
}

TEST(AttitudeController, ClosedLoopConvergesFromLargeTilt) {
  // Kinematic plant: body rate = commanded rate (ideal inner loop).
  cc::AttitudeController<float> ac;
  Q q = cm::quat_from_euler(rad(40.0f), rad(-30.0f), rad(20.0f));
  const Q sp = cm::quat_from_euler(0.0f, 0.0f, rad(-30.0f));
  for (int i = 0; i < 3000; ++i) {
    const V w = ac.update(q, sp) * 1e-3f;
    const Q dq(1.0f, 0.5f * w.x(), 0.5f * w.y(), 0.5f * w.z());
    q = (q * dq).normalized();
  }
  EXPECT_LT(cm::angle_between(q, sp), rad(0.5f));
}
