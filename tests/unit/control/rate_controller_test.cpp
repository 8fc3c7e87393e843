// RateController<T>: PID structure, anti-windup, D on measurement, bad input.
#include "firmware/control/control.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace cc = canopy::control;
namespace cm = canopy::math;
using V = cm::Vec3<float>;

namespace {
constexpr uint32_t kDt = 1000;

cc::RateControllerConfig no_filters() {
  cc::RateControllerConfig c;
  c.gyro_lpf_hz = 0.0f;
  c.dterm_lpf_hz = 0.0f;
  return c;
}
}  // namespace

TEST(RateController, ProportionalTermActsOnRateError) {
  cc::RateController<float> rc;
  auto c = no_filters();
  c.ki[0] = c.ki[1] = c.ki[2] = 0.0f;
  ASSERT_TRUE(rc.configure(c));
  const V out = rc.update(V(1.0f, -2.0f, 0.5f), V::Zero(), kDt);
  EXPECT_FLOAT_EQ(out.x(), 0.15f);
  EXPECT_FLOAT_EQ(out.y(), -0.30f);
  EXPECT_FLOAT_EQ(out.z(), 0.10f);
}

TEST(RateController, DOnMeasurementNoSetpointKick) {
  cc::RateController<float> rc;
  auto c = no_filters();
  c.kp[0] = 0.0f;
  c.ki[0] = 0.0f;
  ASSERT_TRUE(rc.configure(c));
  rc.update(V::Zero(), V::Zero(), kDt);
  // A setpoint step with a steady gyro: D on measurement gives nothing.
  const V out = rc.update(V(5.0f, 0, 0), V::Zero(), kDt);
  EXPECT_FLOAT_EQ(out.x(), 0.0f);
  // A gyro step of +0.1 rad/s in 1 ms: D = -kd * 100 rad/s^2 = -0.3.
  const V out2 = rc.update(V(5.0f, 0, 0), V(0.1f, 0, 0), kDt);
  EXPECT_NEAR(out2.x(), -0.003f * 100.0f, 1e-5f);
}

TEST(RateController, FirstSampleDoesNotKickDTerm) {
  cc::RateController<float> rc;
  ASSERT_TRUE(rc.configure(no_filters()));
  const V out = rc.update(V(2.0f, 0, 0), V(2.0f, 0, 0), kDt);  // large gyro on the first tick
  EXPECT_NEAR(out.x(), 0.0f, 1e-6f);
}

TEST(RateController, IntegratorAccumulatesSteadyError) {
  cc::RateController<float> rc;
  ASSERT_TRUE(rc.configure(no_filters()));
  for (int i = 0; i < 500; ++i) rc.update(V(0.5f, 0, 0), V::Zero(), kDt);
  // I = ki * e * t = 0.2 * 0.5 * 0.5 s = 0.05
  EXPECT_NEAR(rc.integrator().x(), 0.05f, 1e-4f);
}

TEST(RateController, IntegratorClampedToLimit) {
  cc::RateController<float> rc;
  auto c = no_filters();
  c.integrator_limit[0] = 0.1f;
  ASSERT_TRUE(rc.configure(c));
  for (int i = 0; i < 20000; ++i) rc.update(V(2.0f, 0, 0), V::Zero(), kDt);
  EXPECT_NEAR(rc.integrator().x(), 0.1f, 1e-6f);
}

TEST(RateController, IntegratorStopsWhileMixerSaturates) {
  cc::RateController<float> rc;
  ASSERT_TRUE(rc.configure(no_filters()));
  for (int i = 0; i < 100; ++i) rc.update(V(1.0f, 0, 0), V::Zero(), kDt);
  const float before = rc.integrator().x();
  ASSERT_GT(before, 0.0f);
  rc.set_saturated(true);
  for (int i = 0; i < 1000; ++i) rc.update(V(1.0f, 0, 0), V::Zero(), kDt);
  EXPECT_FLOAT_EQ(rc.integrator().x(), before);
}

TEST(RateController, IntegratorMayUnwindWhileSaturated) {
  cc::RateController<float> rc;
  ASSERT_TRUE(rc.configure(no_filters()));
  for (int i = 0; i < 100; ++i) rc.update(V(1.0f, 0, 0), V::Zero(), kDt);
  const float before = rc.integrator().x();
  rc.set_saturated(true);
  for (int i = 0; i < 50; ++i) rc.update(V(-1.0f, 0, 0), V::Zero(), kDt);
  EXPECT_LT(rc.integrator().x(), before);
  EXPECT_GE(rc.integrator().x(), 0.0f - 1e-6f);
}

TEST(RateController, IntegratorFrozenWhileLanded) {
  cc::RateController<float> rc;
  ASSERT_TRUE(rc.configure(no_filters()));
  rc.set_landed(true);
  for (int i = 0; i < 1000; ++i) rc.update(V(1.0f, 1.0f, 1.0f), V::Zero(), kDt);
  EXPECT_EQ(rc.integrator(), V::Zero());
  rc.set_landed(false);
  rc.update(V(1.0f, 1.0f, 1.0f), V::Zero(), kDt);
  EXPECT_GT(rc.integrator().x(), 0.0f);
}

TEST(RateController, OutputLimited) {
  cc::RateController<float> rc;
  auto c = no_filters();
  c.output_limit[1] = 0.25f;
  ASSERT_TRUE(rc.configure(c));
  const V out = rc.update(V(0, 100.0f, 0), V::Zero(), kDt);
  EXPECT_FLOAT_EQ(out.y(), 0.25f);
  const V out2 = rc.update(V(0, -100.0f, 0), V::Zero(), kDt);
  EXPECT_FLOAT_EQ(out2.y(), -0.25f);
}

TEST(RateController, NonFiniteInputIgnoredAndCounted) {
  cc::RateController<float> rc;
  ASSERT_TRUE(rc.configure(no_filters()));
  const V good = rc.update(V(1.0f, 0, 0), V::Zero(), kDt);
  const V i_before = rc.integrator();
  EXPECT_EQ(rc.update(V(NAN, 0, 0), V::Zero(), kDt), good);
  EXPECT_EQ(rc.update(V::Zero(), V(0, INFINITY, 0), kDt), good);
  EXPECT_EQ(rc.update(V::Zero(), V::Zero(), 0), good);
  EXPECT_EQ(rc.stats().rejected_non_finite.value, 2u);
  EXPECT_EQ(rc.stats().rejected_dt.value, 1u);
  EXPECT_EQ(rc.integrator(), i_before);
}

TEST(RateController, RejectsNegativeOrNonFiniteGains) {
  cc::RateController<float> rc;
  auto c = no_filters();
  c.kd[2] = -0.1f;
  EXPECT_EQ(rc.configure(c).error(), cc::ConfigError::kNegativeGain);
  c.kd[2] = NAN;
  EXPECT_EQ(rc.configure(c).error(), cc::ConfigError::kNonFinite);
  c = no_filters();
  c.dterm_lpf_hz = 700.0f;
  EXPECT_EQ(rc.configure(c).error(), cc::ConfigError::kCutoffAboveNyquist);
  EXPECT_FLOAT_EQ(rc.config().kd[2], 0.0f);  // the rejected config was not applied
}

TEST(RateController, ClosedLoopTracksRateStepOnRigidBody) {
  // Plant: roll axis, angular acceleration = torque * k (k = 200 rad/s^2 per unit torque,
  // about a 1 kg quad: 4.2 N differential at 0.16 m over I ~ 0.007 kg m^2 gives ~ 100-200).
  cc::RateController<float> rc;
  ASSERT_TRUE(rc.configure(cc::RateControllerConfig{}));
  constexpr float kTorqueToAccel = 200.0f;
  float w = 0.0f;
  float w_at_100ms = 0.0f, w_max = 0.0f;
  for (int i = 0; i < 4000; ++i) {
    const V out = rc.update(V(2.0f, 0, 0), V(w, 0, 0), kDt);
    w += out.x() * kTorqueToAccel * 1e-3f - 0.5f * 1e-3f;  // with a small disturbance
    if (i == 100) w_at_100ms = w;
    w_max = std::max(w_max, w);
  }
  EXPECT_GT(w_at_100ms, 1.6f);       // responds within ~100 ms
  EXPECT_LT(w_max, 2.0f * 1.25f);    // overshoot below 25 %
  EXPECT_NEAR(w, 2.0f, 0.01f);       // integrator removes the disturbance (slow PI tail)
}

TEST(RateController, FixedIntegratorKeepsSubLsbStepsAt8kHz) {
  // ki * e * dt = 0.2 * 0.05 * 125 us = 1.25e-6 per tick, 0.08 of a Q16.16 LSB: a plain Q16.16
  // integrator would never move. After 1 s the integral must be 0.01.
  using F = cm::Fixed;
  cc::RateController<F> rc;
  auto c = no_filters();
  c.sample_rate_hz = 8000.0f;
  ASSERT_TRUE(rc.configure(c));
  const cm::Vec3<F> sp(F(0.05), F(0), F(0));
  for (int i = 0; i < 8000; ++i) rc.update(sp, cm::Vec3<F>::Zero(), 125);
  EXPECT_NEAR(static_cast<double>(rc.integrator().x()), 0.01, 1e-4);
}

TEST(RateController, FixedClosedLoopMatchesFloatClosedLoop) {
  cc::RateController<float> rf;
  cc::RateController<cm::Fixed> rx;
  ASSERT_TRUE(rf.configure(cc::RateControllerConfig{}));
  ASSERT_TRUE(rx.configure(cc::RateControllerConfig{}));
  float wf = 0.0f, wx = 0.0f;
  double max_diff = 0.0;
  for (int i = 0; i < 2000; ++i) {
    const float sp = (i / 500) % 2 == 0 ? 1.5f : -0.5f;
    const V of = rf.update(V(sp, 0, 0), V(wf, 0, 0), kDt);
    const auto ox = rx.update(cm::cast_vec<cm::Fixed>(V(sp, 0, 0)),
                              cm::cast_vec<cm::Fixed>(V(wx, 0, 0)), kDt);
    wf += of.x() * 200.0f * 1e-3f;
    wx += static_cast<float>(ox.x()) * 200.0f * 1e-3f;
    max_diff = std::max(max_diff, static_cast<double>(std::fabs(wf - wx)));
  }
  EXPECT_LT(max_diff, 5e-3);  // rad/s
}
