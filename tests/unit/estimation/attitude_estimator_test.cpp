// AttitudeEstimator (Mahony) on deterministic synthetic IMU data. Stated limits:
//  - initialisation from accel + mag: within 0.5 deg of truth on the first sample;
//  - 30 deg wrong start, fast gain (default after reset): < 1 deg within 3 s;
//    nominal kp 0.25 only: < 1 deg within 40 s;
//  - constant gyro bias (0.02, -0.015, 0.01) rad/s learned within 0.002 rad/s in 90 s;
//  - rotation profile up to ~1 rad/s with noise: < 1 deg error after a 5 s settle.
#include "firmware/estimation/estimation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "tests/unit/estimation/synthetic_flight.hpp"

namespace ce = canopy::estimation;
namespace cm = canopy::math;
using canopy::testing::deg;
using canopy::testing::Quatd;
using canopy::testing::rad;
using canopy::testing::SyntheticImu;
using canopy::testing::SyntheticImuConfig;
using canopy::testing::Vec3d;

namespace {

constexpr int kMagDivider = 10;  // 100 Hz mag on a 1 kHz IMU

struct Runner {
  ce::AttitudeEstimator<float> est;
  SyntheticImu imu;
  int n = 0;
  bool use_mag = true;
  explicit Runner(const SyntheticImuConfig& c) : imu(c) { est.reset(); }
  canopy::testing::ImuTruthSample step() {
    const auto s = imu.step();
    if (use_mag && n % kMagDivider == 0) est.set_mag(cm::cast_vec<float>(s.mag));
    EXPECT_TRUE(est.update(cm::cast_vec<float>(s.gyro), cm::cast_vec<float>(s.accel), s.dt_us));
    ++n;
    return s;
  }
  double error_deg() const { return deg(cm::angle_between(est.attitude(), imu.truth())); }
};

}  // namespace

TEST(AttitudeEstimator, InitialisesFromAccelAndMagOnFirstSample) {
  SyntheticImuConfig c;
  c.initial = cm::quat_from_euler(rad(20.0), rad(-10.0), rad(60.0));
  Runner r(c);
  EXPECT_FALSE(r.est.initialised());
  r.step();
  ASSERT_TRUE(r.est.initialised());
  EXPECT_LT(r.error_deg(), 0.5);
  const auto e = r.est.euler();
  EXPECT_NEAR(deg(e.yaw), 60.0, 0.5);
}

TEST(AttitudeEstimator, ConvergesFrom30DegWrongAttitudeWithin3sUsingFastGain) {
  SyntheticImuConfig c;
  Runner r(c);
  r.step();
  r.est.reset();  // fast convergence armed for 3 s
  r.est.set_attitude(cm::quat_from_euler(rad(30.0), 0.0, 0.0).cast<float>());
  ASSERT_GT(r.error_deg(), 29.0);
  for (int i = 0; i < 3000; ++i) r.step();
  EXPECT_LT(r.error_deg(), 1.0);
}

TEST(AttitudeEstimator, ConvergesFrom30DegWrongAttitudeWithin40sAtNominalGain) {
  SyntheticImuConfig c;
  c.dt_us = 2000;  // 500 Hz keeps the 40 s run short under sanitizers
  c.gyro_noise = 0.003;
  c.accel_noise = 0.05;
  Runner r(c);
  r.est.set_fast_convergence(false);
  r.est.set_attitude(cm::quat_from_euler(rad(-20.0), rad(22.4), 0.0).cast<float>());
  ASSERT_GT(r.error_deg(), 29.0);
  double at10 = 0.0;
  for (int i = 0; i < 20000; ++i) {
    r.step();
    if (i == 5000) at10 = r.error_deg();
  }
  EXPECT_LT(at10, 15.0);  // it is converging, not jumping
  EXPECT_GT(at10, 1.0);   // and the nominal gain really is slow (kp = 0.25 1/s)
  EXPECT_LT(r.error_deg(), 1.0);
}

TEST(AttitudeEstimator, EstimatesConstantGyroBias) {
  SyntheticImuConfig c;
  c.dt_us = 2000;
  c.gyro_bias = Vec3d(0.02, -0.015, 0.01);
  c.gyro_noise = 0.002;
  c.initial = cm::quat_from_euler(rad(5.0), rad(-3.0), rad(100.0));
  Runner r(c);
  for (int i = 0; i < 45000; ++i) r.step();  // 90 s
  const auto b = r.est.gyro_bias();
  std::printf("bias estimate %.4f %.4f %.4f rad/s (true 0.02 -0.015 0.01), attitude error %.3f deg\n",
              b.x(), b.y(), b.z(), r.error_deg());
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(b[i], c.gyro_bias[i], 0.002) << "axis " << i;
  EXPECT_LT(r.error_deg(), 0.5);
  // rates() is bias corrected: at rest it reads ~0.
  EXPECT_LT(r.est.rates().norm(), 0.01f);
}

TEST(AttitudeEstimator, BiasEstimateIsClampedToConfiguredLimit) {
  SyntheticImuConfig c;
  c.dt_us = 2000;
  c.gyro_bias = Vec3d(0.4, 0.0, 0.0);
  Runner r(c);
  ce::AttitudeEstimatorConfig ec;
  ec.max_bias_rad_s = 0.1f;
  ec.bias_learn_max_rate_rad_s = 1.0f;
  r.est.set_config(ec);
  for (int i = 0; i < 15000; ++i) r.step();
  EXPECT_LE(std::fabs(r.est.gyro_bias().x()), 0.1f + 1e-6f);
  EXPECT_GT(std::fabs(r.est.gyro_bias().x()), 0.09f);
}

TEST(AttitudeEstimator, TracksRotationProfileWithin1Deg) {
  SyntheticImuConfig c;
  c.rate_amplitude = Vec3d(1.0, 0.8, 0.6);
  c.gyro_noise = 0.003;
  c.accel_noise = 0.05;
  c.mag_noise = 0.002;
  Runner r(c);
  double max_err = 0.0;
  for (int i = 0; i < 30000; ++i) {
    r.step();
    if (i > 5000) max_err = std::max(max_err, r.error_deg());
  }
  std::printf("rotation profile: max attitude error %.3f deg after 5 s\n", max_err);
  EXPECT_LT(max_err, 1.0);
}

TEST(AttitudeEstimator, AccelGatedUnderHighG) {
  // Level vehicle with a sustained 0.6 g lateral acceleration (|a| = 1.17 g): an ungated filter
  // would tilt toward the apparent vertical (~31 deg away); the gated one keeps the gyro.
  SyntheticImuConfig c;
  c.extra_accel_world = Vec3d(0.6 * 9.80665, 0.0, 0.0);
  Runner gated(c);
  Runner ungated(c);
  ce::AttitudeEstimatorConfig wide;
  wide.accel_gate_max_g = 3.0f;
  ungated.est.set_config(wide);
  for (Runner* r : {&gated, &ungated}) {
    r->use_mag = false;
    r->est.set_fast_convergence(false);
    r->est.set_attitude(Quatd::Identity().cast<float>());
  }
  for (int i = 0; i < 10000; ++i) {
    gated.step();
    ungated.step();
  }
  EXPECT_TRUE(gated.est.accel_gated());
  EXPECT_GE(gated.est.stats().accel_gated.value, 10000u);
  EXPECT_LT(gated.error_deg(), 0.1);
  EXPECT_GT(ungated.error_deg(), 5.0);
}

TEST(AttitudeEstimator, MagnetometerOnlyChangesYaw) {
  SyntheticImuConfig c;
  c.dt_us = 2000;
  c.initial = cm::quat_from_euler(rad(10.0), rad(-15.0), rad(0.0));
  c.mag_world = Vec3d(0.15, 0.0, 0.55);  // strong inclination
  Runner r(c);
  ce::AttitudeEstimatorConfig ec;
  ec.kp = 0.0f;  // no accelerometer: any tilt change would have to come from the mag
  ec.ki = 0.0f;
  r.est.set_config(ec);
  r.est.set_fast_convergence(false);
  r.est.set_attitude(cm::quat_from_euler(rad(10.0), rad(-15.0), rad(40.0)).cast<float>());
  for (int i = 0; i < 10000; ++i) r.step();  // 20 s
  const auto e = r.est.euler();
  EXPECT_NEAR(deg(e.roll), 10.0, 0.05);
  EXPECT_NEAR(deg(e.pitch), -15.0, 0.05);
  EXPECT_NEAR(deg(cm::wrap_pi(static_cast<double>(e.yaw))), 0.0, 1.0);
}

TEST(AttitudeEstimator, YawFollowsMagnetometerWithDeclination) {
  SyntheticImuConfig c;
  c.mag_world = Vec3d(0.2 * std::cos(rad(10.0)), 0.2 * std::sin(rad(10.0)), 0.4);
  c.initial = cm::quat_from_euler(0.0, 0.0, rad(30.0));
  Runner r(c);
  ce::AttitudeEstimatorConfig ec;
  ec.mag_declination_rad = static_cast<float>(rad(10.0));
  r.est.set_config(ec);
  for (int i = 0; i < 5000; ++i) r.step();
  EXPECT_NEAR(deg(r.est.euler().yaw), 30.0, 0.5);
}

TEST(AttitudeEstimator, RejectsNonFiniteInputAndKeepsState) {
  SyntheticImuConfig c;
  Runner r(c);
  for (int i = 0; i < 100; ++i) r.step();
  const auto before = r.est.attitude();
  const cm::Vec3<float> good(0.0f, 0.0f, -9.8f);
  EXPECT_FALSE(r.est.update(cm::Vec3<float>(NAN, 0, 0), good, 1000));
  EXPECT_FALSE(r.est.update(cm::Vec3<float>::Zero(), cm::Vec3<float>(0, INFINITY, 0), 1000));
  EXPECT_FALSE(r.est.set_mag(cm::Vec3<float>(NAN, 0, 0)));
  EXPECT_FALSE(r.est.set_mag(cm::Vec3<float>::Zero()));
  EXPECT_EQ(r.est.stats().rejected_non_finite.value, 4u);
  EXPECT_EQ(r.est.attitude().coeffs(), before.coeffs());
  EXPECT_TRUE(cm::is_finite(r.est.attitude()));
}

TEST(AttitudeEstimator, RejectsZeroAndHugeTimeSteps) {
  ce::AttitudeEstimator<float> est;
  est.reset();
  const cm::Vec3<float> g(0.0f, 0.0f, -9.80665f);
  EXPECT_FALSE(est.update(cm::Vec3<float>::Zero(), g, 0));
  EXPECT_FALSE(est.update(cm::Vec3<float>::Zero(), g, 2000000));
  EXPECT_EQ(est.stats().rejected_dt.value, 2u);
  EXPECT_FALSE(est.initialised());
  EXPECT_TRUE(est.update(cm::Vec3<float>::Zero(), g, 1000));
  EXPECT_TRUE(est.initialised());
}

TEST(AttitudeEstimator, FixedConvergesFrom30DegAndLearnsBias) {
  using F = cm::Fixed;
  SyntheticImuConfig c;
  c.dt_us = 2000;
  c.gyro_bias = Vec3d(0.02, -0.015, 0.01);
  SyntheticImu imu(c);
  ce::AttitudeEstimator<F> est;
  est.reset();
  est.set_attitude(cm::cast_quat<F>(cm::quat_from_euler(rad(30.0), 0.0, 0.0)));
  for (int i = 0; i < 30000; ++i) {  // 60 s
    const auto s = imu.step();
    if (i % 5 == 0) est.set_mag(cm::cast_vec<F>(s.mag));
    ASSERT_TRUE(est.update(cm::cast_vec<F>(s.gyro), cm::cast_vec<F>(s.accel), s.dt_us));
    if (i == 1500) {  // 3 s: fast gain phase over; the unlearned bias still tilts it a little
      EXPECT_LT(deg(cm::angle_between(est.attitude(), imu.truth())), 2.5);
    }
  }
  EXPECT_LT(deg(cm::angle_between(est.attitude(), imu.truth())), 0.5);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(static_cast<double>(est.gyro_bias()[i]), c.gyro_bias[i], 0.002) << "axis " << i;
  }
}
