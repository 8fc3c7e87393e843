// PositionEstimator on a synthetic translation (level, yawed 30 deg, 2 m above flat ground):
// 1 kHz accel, 50 Hz rangefinder and optical flow with noise. Stated limits: position within
// 0.15 m horizontally and 0.05 m vertically over 30 s, velocity within 0.1 m/s.
#include "firmware/estimation/estimation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "tests/unit/estimation/synthetic_flight.hpp"

namespace ce = canopy::estimation;
namespace cm = canopy::math;
namespace hal = canopy::hal;
using canopy::testing::rad;
using canopy::testing::Vec3d;

namespace {

constexpr uint32_t kImuDtUs = 1000;
constexpr int kSensorDivider = 20;  // 50 Hz range + flow

struct Translation {
  // p(t) in NED: a lazy figure in N/E, gentle height change around 2 m.
  static Vec3d pos(double t) {
    return Vec3d(1.5 * std::sin(0.4 * t), 1.0 * (1.0 - std::cos(0.3 * t)),
                 -2.0 - 0.3 * std::sin(0.5 * t));
  }
  static Vec3d vel(double t) {
    return Vec3d(0.6 * std::cos(0.4 * t), 0.3 * std::sin(0.3 * t), -0.15 * std::cos(0.5 * t));
  }
  static Vec3d acc(double t) {
    return Vec3d(-0.24 * std::sin(0.4 * t), 0.09 * std::cos(0.3 * t), 0.075 * std::sin(0.5 * t));
  }
};

struct Sim {
  ce::PositionEstimator est;
  cm::Quat<double> att = cm::quat_from_euler(0.0, 0.0, rad(30.0));
  Vec3d accel_bias{0.0, 0.0, 0.0};
  double range_noise = 0.01, flow_noise = 0.0005, accel_noise = 0.05;
  std::mt19937 rng{7};
  std::normal_distribution<double> n{0.0, 1.0};
  uint64_t t_us = 1000000;
  int k = 0;
  bool send_range = true, send_flow = true;
  Vec3d flow_acc{0, 0, 0};

  Sim() { est.reset(); }
  double t() const { return static_cast<double>(t_us - 1000000) * 1e-6; }

  void step() {
    t_us += kImuDtUs;
    ++k;
    const double tt = t();
    const Vec3d f_w = Translation::acc(tt) - Vec3d(0, 0, 9.80665);
    Vec3d f_b = att.conjugate() * f_w + accel_bias;
    f_b += Vec3d(n(rng), n(rng), n(rng)) * accel_noise;
    est.predict(t_us, att.cast<float>(), cm::cast_vec<float>(f_b));
    // Flow accumulates continuously; read out at 50 Hz.
    const Vec3d v_b = att.conjugate() * Translation::vel(tt);
    const double h = -Translation::pos(tt).z();
    flow_acc.x() += (v_b.y() / h) * kImuDtUs * 1e-6;
    flow_acc.y() += (-v_b.x() / h) * kImuDtUs * 1e-6;
    if (k % kSensorDivider == 0) {
      if (send_range) {
        hal::RangeSample r;
        r.timestamp_us = t_us;
        r.range_m = static_cast<float>(h + n(rng) * range_noise);
        r.valid = true;
        est.update_range(r);
      }
      if (send_flow) {
        hal::FlowSample f;
        f.timestamp_us = t_us;
        f.integration_interval_s = kSensorDivider * kImuDtUs * 1e-6f;
        f.flow_integral_rad = {static_cast<float>(flow_acc.x() + n(rng) * flow_noise),
                               static_cast<float>(flow_acc.y() + n(rng) * flow_noise)};
        f.gyro_integral_rad = {0.0f, 0.0f};
        f.quality = 200;
        est.update_flow(f);
      }
      flow_acc = Vec3d::Zero();
    }
  }
};

}  // namespace

TEST(PositionEstimator, TracksSyntheticTranslationFromFlowAndRange) {
  Sim s;
  // Start the estimator at the true origin (it never sees the truth afterwards).
  double max_xy = 0, max_z = 0, max_v = 0;
  for (int i = 0; i < 30000; ++i) {
    s.step();
    if (i < 1000) continue;
    const auto& e = s.est.estimate();
    ASSERT_TRUE(e.z_valid);
    ASSERT_TRUE(e.xy_valid);
    const Vec3d p = Translation::pos(s.t());
    const Vec3d v = Translation::vel(s.t());
    max_xy = std::max(max_xy, std::hypot(e.position_ned_m.x() - p.x(), e.position_ned_m.y() - p.y()));
    max_z = std::max(max_z, std::fabs(e.position_ned_m.z() - p.z()));
    max_v = std::max(max_v, (e.velocity_ned_m_s.cast<double>() - v).norm());
  }
  std::printf("max_xy %.3f max_z %.3f max_v %.3f\n", max_xy, max_z, max_v);
  EXPECT_LT(max_xy, 0.15);
  EXPECT_LT(max_z, 0.05);
  EXPECT_LT(max_v, 0.1);
}

TEST(PositionEstimator, VerticalFilterLearnsAccelerometerBias) {
  Sim s;
  s.accel_bias = Vec3d(0.0, 0.0, 0.3);
  for (int i = 0; i < 20000; ++i) s.step();
  const auto& e = s.est.estimate();
  EXPECT_NEAR(e.height_agl_m, -Translation::pos(s.t()).z(), 0.05);
  // Body Z = world Down when level: the bias state cancels the +0.3 m/s^2 error.
  EXPECT_NEAR(e.accel_bias_down_m_s2, -0.3f, 0.05f);
}

TEST(PositionEstimator, HeightInvalidAfterRangeTimeout) {
  Sim s;
  for (int i = 0; i < 2000; ++i) s.step();
  EXPECT_TRUE(s.est.estimate().z_valid);
  s.send_range = false;
  const uint32_t timeout_ms = ce::PositionEstimatorConfig{}.range_timeout_us / 1000;
  for (uint32_t i = 0; i + 20 < timeout_ms; ++i) s.step();
  EXPECT_TRUE(s.est.estimate().z_valid) << "dead reckoning within the timeout";
  for (int i = 0; i < 50; ++i) s.step();   // past the timeout
  EXPECT_FALSE(s.est.estimate().z_valid);
  EXPECT_FALSE(s.est.estimate().xy_valid);  // flow needs a height
  EXPECT_GT(s.est.stats().rejected_flow.value, 0u);
  s.send_range = true;
  for (int i = 0; i < 100; ++i) s.step();
  EXPECT_TRUE(s.est.estimate().z_valid);
  EXPECT_NEAR(s.est.estimate().height_agl_m, -Translation::pos(s.t()).z(), 0.1);
}

TEST(PositionEstimator, HorizontalInvalidAfterFlowTimeout) {
  Sim s;
  for (int i = 0; i < 2000; ++i) s.step();
  EXPECT_TRUE(s.est.estimate().xy_valid);
  s.send_flow = false;
  const uint32_t timeout_ms = ce::PositionEstimatorConfig{}.flow_timeout_us / 1000;
  for (uint32_t i = 0; i < timeout_ms + 50; ++i) s.step();
  EXPECT_TRUE(s.est.estimate().z_valid);
  EXPECT_FALSE(s.est.estimate().xy_valid);
}

TEST(PositionEstimator, FlowFromPureRotationGivesNoVelocity) {
  ce::PositionEstimator est;
  est.reset();
  const auto level = cm::Quat<float>::Identity();
  const cm::Vec3<float> f(0.0f, 0.0f, -9.80665f);
  uint64_t t = 1000;
  for (int i = 0; i < 1000; ++i) {
    t += 1000;
    est.predict(t, level, f);
    if (i % 20 == 0) {
      hal::RangeSample r{t, 1.5f, true};
      est.update_range(r);
      hal::FlowSample fl;
      fl.timestamp_us = t;
      fl.integration_interval_s = 0.02f;
      fl.flow_integral_rad = {0.01f, -0.008f};  // the camera saw only the body rotating
      fl.gyro_integral_rad = {0.01f, -0.008f};
      fl.quality = 255;
      est.update_flow(fl);
    }
  }
  EXPECT_TRUE(est.estimate().xy_valid);
  EXPECT_LT(est.estimate().velocity_ned_m_s.head<2>().norm(), 1e-3f);
}

TEST(PositionEstimator, RejectsNonFiniteAndBadSamples) {
  ce::PositionEstimator est;
  est.reset();
  EXPECT_FALSE(est.predict(1000, cm::Quat<float>(NAN, 0, 0, 0), cm::Vec3<float>::Zero()));
  EXPECT_FALSE(est.predict(1000, cm::Quat<float>::Identity(), cm::Vec3<float>(0, NAN, 0)));
  hal::RangeSample r{1000, NAN, true};
  EXPECT_FALSE(est.update_range(r));
  hal::RangeSample out_of_range{1000, 50.0f, true};
  EXPECT_FALSE(est.update_range(out_of_range));
  hal::RangeSample no_return{1000, 1.0f, false};
  EXPECT_FALSE(est.update_range(no_return));
  hal::FlowSample f;
  f.timestamp_us = 1000;
  f.integration_interval_s = 0.02f;
  f.flow_integral_rad = {INFINITY, 0.0f};
  EXPECT_FALSE(est.update_flow(f));
  f.flow_integral_rad = {0.0f, 0.0f};
  f.quality = 255;
  EXPECT_FALSE(est.update_flow(f));  // no height yet
  EXPECT_EQ(est.stats().rejected_non_finite.value, 4u);
  EXPECT_EQ(est.stats().rejected_range.value, 2u);
  EXPECT_EQ(est.stats().rejected_flow.value, 1u);
  const auto& e = est.estimate();
  EXPECT_TRUE(cm::is_finite(e.position_ned_m));
  EXPECT_FALSE(e.z_valid);
}

TEST(PositionEstimator, RejectsLowQualityFlow) {
  ce::PositionEstimator est;
  est.reset();
  est.predict(1000, cm::Quat<float>::Identity(), cm::Vec3<float>(0, 0, -9.80665f));
  est.update_range(hal::RangeSample{1000, 1.0f, true});
  hal::FlowSample f;
  f.timestamp_us = 1000;
  f.integration_interval_s = 0.02f;
  f.quality = 3;
  EXPECT_FALSE(est.update_flow(f));
  f.quality = 200;
  EXPECT_TRUE(est.update_flow(f));
}
