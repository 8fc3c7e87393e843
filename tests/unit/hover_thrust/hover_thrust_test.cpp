// The hover-thrust Kalman filter on a simulated vertical axis: a_up = g (T / h - 1) + noise,
// with the collective a hover-seeking loop would give (the estimate's T plus a climb/descent
// pattern), so the filter sees both hover and off-hover thrust.
#include "firmware/hover_thrust/hover_thrust.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace {

using canopy::hover_thrust::Config;
using canopy::hover_thrust::ConfigError;
using canopy::hover_thrust::Estimator;
using canopy::hover_thrust::Input;

constexpr float kG = 9.80665f;
constexpr float kDt = 0.004f;   // 250 Hz, the altitude loop's rate

struct Axis {
  std::mt19937 rng{7};
  std::normal_distribution<float> noise{0.0f, 0.8f};   // vibration on the accelerometer
  float t = 0.0f;
  // One update: a collective around the estimate (+-10 % climb/descent pattern) and the true
  // vertical acceleration it gives.
  Input step(const Estimator& e, float h_true) {
    t += kDt;
    const float T = std::fmin(1.0f, e.hover_thrust() * (1.0f + 0.1f * std::sin(2.0f * t)));
    return {kDt, T, kG * (T / h_true - 1.0f) + noise(rng), true};
  }
};

float fly(Estimator& e, Axis& a, float h_true, float seconds) {
  for (int i = 0; i < static_cast<int>(seconds / kDt); ++i) e.update(a.step(e, h_true));
  return e.hover_thrust();
}

TEST(HoverThrust, ConvergesToTheTrueHoverThrustFromTheDefaultGuess) {
  // 0.35 (light quad, strong motors) .. 0.85 (a 1.45 kg quad on the default motors).
  for (const float truth : {0.35f, 0.587f, 0.72f, 0.85f}) {
    Estimator e;
    Axis a;
    const float h = fly(e, a, truth, 5.0f);
    EXPECT_NEAR(h, truth, 0.01f) << "truth " << truth;
    EXPECT_TRUE(e.valid()) << "std " << e.status().std;
    // Gaussian vibration beyond the 3-sigma gate: a few per thousand, not more.
    EXPECT_LT(e.status().rejected, e.status().fused / 50u) << "truth " << truth << ": the gate refused honest flight";
  }
}

TEST(HoverThrust, StaysWithinItsBounds) {
  Estimator e;   // max 0.9
  Axis a;
  EXPECT_LE(fly(e, a, 0.97f, 5.0f), 0.9f);
  EXPECT_GE(e.hover_thrust(), 0.89f) << "it should sit at the bound, not elsewhere";
}

TEST(HoverThrust, FollowsADrainingBattery) {
  Estimator e;
  Axis a;
  fly(e, a, 0.55f, 5.0f);
  float truth = 0.55f;
  for (int i = 0; i < static_cast<int>(20.0f / kDt); ++i) {
    truth += 0.05f * kDt / 20.0f;   // +0.05 over 20 s
    e.update(a.step(e, truth));
  }
  EXPECT_NEAR(e.hover_thrust(), truth, 0.015f);
}

TEST(HoverThrust, ResetOnArmingStartsFromTheGuessAgain) {
  Estimator e;
  Axis a;
  fly(e, a, 0.7f, 3.0f);
  ASSERT_GT(e.hover_thrust(), 0.65f);
  e.reset();
  EXPECT_FLOAT_EQ(e.hover_thrust(), 0.5f);
  EXPECT_FLOAT_EQ(e.status().std, 0.1f);
  EXPECT_FALSE(e.valid());
  EXPECT_EQ(e.status().fused, 0u);
}

TEST(HoverThrust, OnTheGroundAndWithBadInputsItLearnsNothing) {
  Estimator e;
  EXPECT_FALSE(e.update({kDt, 0.3f, -kG, false})) << "landed: the ground carries the weight";
  EXPECT_FALSE(e.update({kDt, NAN, 0.0f, true}));
  EXPECT_FALSE(e.update({kDt, 0.5f, INFINITY, true}));
  EXPECT_FALSE(e.update({0.0f, 0.5f, 0.0f, true}));
  EXPECT_FALSE(e.update({-1.0f, 0.5f, 0.0f, true}));
  EXPECT_FALSE(e.update({kDt, 0.0f, -kG, true})) << "motors idle: no information";
  EXPECT_FALSE(e.update({kDt, 1.5f, 0.0f, true}));
  EXPECT_EQ(e.status().skipped, 7u);
  EXPECT_FLOAT_EQ(e.hover_thrust(), 0.5f);
}

TEST(HoverThrust, ABumpBeyondTheGateIsNotFused) {
  Estimator e;
  Axis a;
  fly(e, a, 0.6f, 5.0f);
  const float before = e.hover_thrust();
  const uint32_t rejected = e.status().rejected;
  EXPECT_FALSE(e.update({kDt, before, 60.0f, true})) << "a hard landing-gear bump";
  EXPECT_FLOAT_EQ(e.hover_thrust(), before);
  EXPECT_EQ(e.status().rejected, rejected + 1u);
  EXPECT_GT(e.status().test_ratio, e.config().gate_sigmas);
}

TEST(HoverThrust, AHugeTimeStepIsClamped) {
  Estimator a, b;
  a.update({0.1f, 0.6f, 1.0f, true});
  b.update({1000.0f, 0.6f, 1.0f, true});
  EXPECT_FLOAT_EQ(a.hover_thrust(), b.hover_thrust());
}

TEST(HoverThrust, BadConfigurationsAreRefusedByRule) {
  Estimator e;
  Config c;
  c.min = 0.6f;
  c.max = 0.4f;
  EXPECT_EQ(e.set_config(c), ConfigError::kBounds);
  c = Config{};
  c.initial = 0.95f;
  EXPECT_EQ(e.set_config(c), ConfigError::kInitial);
  c = Config{};
  c.accel_noise_min = 0.0f;
  EXPECT_EQ(e.set_config(c), ConfigError::kNoise);
  c = Config{};
  c.noise_adapt_tau_s = NAN;
  EXPECT_EQ(e.set_config(c), ConfigError::kTime);
  c = Config{};
  c.gravity = -9.8f;
  EXPECT_EQ(e.set_config(c), ConfigError::kGravity);
  EXPECT_STREQ(canopy::hover_thrust::to_string(ConfigError::kBounds), "bounds must satisfy 0 < min < max < 1");
  EXPECT_FLOAT_EQ(e.config().min, 0.1f) << "a refused config leaves the old one";
  c = Config{};
  c.initial = 0.6f;
  EXPECT_EQ(e.set_config(c), ConfigError::kNone);
  EXPECT_FLOAT_EQ(e.hover_thrust(), 0.6f);
}

}  // namespace
