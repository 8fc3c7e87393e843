// Mixer<T>: Algorithm 1 signs, implied geometry, desaturation, saturation report.
#include "firmware/control/control.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace cc = canopy::control;
namespace cm = canopy::math;
using V = cm::Vec3<float>;

TEST(Mixer, MixerSignsMatchAlgorithm1) {
  cc::Mixer<float> m;
  const float t = 0.5f, roll = 0.03f, pitch = 0.05f, yaw = 0.07f;
  const float* o = m.mix(t, V(roll, pitch, yaw));
  EXPECT_FALSE(m.saturated());
  EXPECT_FLOAT_EQ(o[0], t - yaw + roll + pitch);  // PWM1
  EXPECT_FLOAT_EQ(o[1], t + yaw - roll + pitch);  // PWM2
  EXPECT_FLOAT_EQ(o[2], t - yaw - roll - pitch);  // PWM3
  EXPECT_FLOAT_EQ(o[3], t + yaw + roll - pitch);  // PWM4
}

TEST(Mixer, DocumentedGeometryProducesCommandedTorques) {
  // Positions (x fwd, y right) and spin (+1 = counter-clockwise seen from above, which pushes
  // the body clockwise = +yaw) as documented in control.hpp.
  const float pos[4][2] = {{1, -1}, {1, 1}, {-1, 1}, {-1, -1}};
  const float ccw[4] = {-1, +1, -1, +1};
  cc::Mixer<float> m;
  for (int axis = 0; axis < 3; ++axis) {
    V tq = V::Zero();
    tq[axis] = 0.1f;
    const float* o = m.mix(0.5f, tq);
    float roll = 0, pitch = 0, yaw = 0;
    for (int i = 0; i < 4; ++i) {
      const float df = o[i] - 0.5f;
      roll += -pos[i][1] * df;
      pitch += pos[i][0] * df;
      yaw += ccw[i] * df;
    }
    EXPECT_GT(axis == 0 ? roll : (axis == 1 ? pitch : yaw), 0.0f) << "axis " << axis;
    EXPECT_NEAR(axis == 0 ? pitch : roll, 0.0f, 1e-6f);
    if (axis != 2) {
      EXPECT_NEAR(yaw, 0.0f, 1e-6f);
    }
  }
}

TEST(Mixer, OutputsStayInUnitRange) {
  cc::Mixer<float> m;
  for (float t = -0.5f; t <= 1.5f; t += 0.25f) {
    for (float r = -2.0f; r <= 2.0f; r += 0.5f) {
      for (float y = -1.0f; y <= 1.0f; y += 0.5f) {
        const float* o = m.mix(t, V(r, -0.5f * r, y));
        for (int i = 0; i < 4; ++i) {
          EXPECT_GE(o[i], 0.0f);
          EXPECT_LE(o[i], 1.0f);
        }
      }
    }
  }
}

TEST(Mixer, AirmodeKeepsRollAuthorityAtZeroThrottle) {
  cc::Mixer<float> m;
  const float* o = m.mix(0.0f, V(0.2f, 0.0f, 0.0f));
  // Left motors (1, 4) minus right motors (2, 3) still shows the full 2 * 0.2 difference.
  EXPECT_NEAR((o[0] + o[3]) - (o[1] + o[2]), 0.8f, 1e-6f);
  EXPECT_NEAR(std::min(std::min(o[0], o[1]), std::min(o[2], o[3])), 0.0f, 1e-6f);
  EXPECT_TRUE(m.saturated());  // collective was raised
}

TEST(Mixer, WithoutAirmodeRollIsClippedAtZeroThrottle) {
  cc::Mixer<float> m;
  m.configure({false});
  const float* o = m.mix(0.0f, V(0.2f, 0.0f, 0.0f));
  EXPECT_NEAR((o[0] + o[3]) - (o[1] + o[2]), 0.4f, 1e-6f);  // half the authority lost
  EXPECT_TRUE(m.saturated());
}

TEST(Mixer, KeepsRollAuthorityAtFullThrottle) {
  cc::Mixer<float> m;
  const float* o = m.mix(1.0f, V(0.0f, 0.2f, 0.0f));
  EXPECT_NEAR((o[0] + o[1]) - (o[2] + o[3]), 0.8f, 1e-6f);
  EXPECT_NEAR(std::max(std::max(o[0], o[1]), std::max(o[2], o[3])), 1.0f, 1e-6f);
  EXPECT_TRUE(m.saturated());
}

TEST(Mixer, YawReducedFirstWhenSpreadTooLarge) {
  cc::Mixer<float> m;
  // Roll/pitch spread 0.8; full yaw would make it 1.2 -> yaw reduced to fit (k = 0.75).
  const float* o = m.mix(0.5f, V(0.2f, 0.2f, 0.4f));
  EXPECT_TRUE(m.saturated());
  EXPECT_LT(m.yaw_scale(), 1.0f);
  EXPECT_NEAR(m.yaw_scale(), 0.75f, 1e-5f);
  const float roll = ((o[0] + o[3]) - (o[1] + o[2])) / 4.0f;
  const float pitch = ((o[0] + o[1]) - (o[2] + o[3])) / 4.0f;
  EXPECT_NEAR(roll, 0.2f, 1e-5f);
  EXPECT_NEAR(pitch, 0.2f, 1e-5f);
  float mx = 0, mn = 1;
  for (int i = 0; i < 4; ++i) {
    mx = std::max(mx, o[i]);
    mn = std::min(mn, o[i]);
  }
  EXPECT_NEAR(mx - mn, 1.0f, 1e-5f);  // uses the full range, no more
}

TEST(Mixer, RollPitchScaledWhenTheyAloneDoNotFit) {
  cc::Mixer<float> m;
  const float* o = m.mix(0.5f, V(0.5f, 0.5f, 0.3f));  // spread 2.0
  EXPECT_TRUE(m.saturated());
  // Yaw keeps what still fits after scaling: pairs (2,3) limit it to 0.5 / 0.6.
  EXPECT_NEAR(m.yaw_scale(), 0.5f / 0.6f, 1e-5f);
  const float roll = ((o[0] + o[3]) - (o[1] + o[2])) / 4.0f;
  const float pitch = ((o[0] + o[1]) - (o[2] + o[3])) / 4.0f;
  EXPECT_NEAR(roll / pitch, 1.0f, 1e-5f);  // direction of the demand kept
  EXPECT_NEAR(roll, 0.25f, 1e-5f);
}

TEST(Mixer, NotSaturatedInNormalFlight) {
  cc::Mixer<float> m;
  m.mix(0.6f, V(0.05f, -0.03f, 0.02f));
  EXPECT_FALSE(m.saturated());
  EXPECT_FLOAT_EQ(m.yaw_scale(), 1.0f);
}

TEST(Mixer, NonFiniteInputKeepsPreviousOutputs) {
  cc::Mixer<float> m;
  const float* o = m.mix(0.6f, V(0.05f, 0.0f, 0.0f));
  const float o0 = o[0];
  m.mix(NAN, V::Zero());
  m.mix(0.5f, V(0.0f, INFINITY, 0.0f));
  EXPECT_EQ(m.outputs()[0], o0);
  EXPECT_EQ(m.rejected().value, 2u);
}

TEST(Mixer, OutputIsContinuousAcrossRollPitchScalingBoundary) {
  cc::Mixer<float> m;
  float prev[4] = {0, 0, 0, 0};
  for (int k = 0; k <= 200; ++k) {
    const float rp = 0.45f + 0.0005f * static_cast<float>(k);  // spread crosses 1.0 at rp = 0.5
    const float* o = m.mix(0.4f, V(-rp * 0.6f, rp * 0.4f, 0.08f));
    if (k > 0) {
      for (int i = 0; i < 4; ++i) EXPECT_NEAR(o[i], prev[i], 3e-3f) << "k " << k;
    }
    for (int i = 0; i < 4; ++i) prev[i] = o[i];
  }
}

TEST(Mixer, FixedMatchesFloat) {
  cc::Mixer<float> mf;
  cc::Mixer<cm::Fixed> mx;
  double max_err = 0.0;
  for (int k = 0; k < 2000; ++k) {
    const float t = 0.5f + 0.5f * std::sin(0.013f * static_cast<float>(k));
    const V tq(0.6f * std::sin(0.021f * static_cast<float>(k)), 0.5f * std::sin(0.017f * static_cast<float>(k) + 1.0f), 0.4f * std::sin(0.011f * static_cast<float>(k)));
    const float* of = mf.mix(t, tq);
    const cm::Fixed* ox = mx.mix(cm::Fixed(t), cm::cast_vec<cm::Fixed>(tq));
    for (int i = 0; i < 4; ++i) max_err = std::max(max_err, std::fabs(static_cast<double>(ox[i]) - of[i]));
    EXPECT_EQ(mf.saturated(), mx.saturated()) << k;
  }
  EXPECT_LT(max_err, 2e-3);
}
