// crash_detect: each signature trips after its hold time and only then; normal flight,
// landings and a pilot's throttle cut never do.
#include "firmware/stages/crash_detect/crash_detect.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace {

using canopy::stages::Crash;
using canopy::stages::CrashDetector;
using canopy::stages::CrashInput;
using V = canopy::math::Vec3<float>;

constexpr uint64_t kTickUs = 2000;   // 500 Hz
constexpr float kG = 9.80665f;

CrashInput hovering() {
  CrashInput in;
  in.armed = true;
  in.in_air = true;
  in.accel_m_s2 = V(0, 0, -kG);
  in.collective = 0.55f;
  return in;
}

// Runs `ticks` ticks from in.now_us; returns the first crash and the time it came.
Crash run(CrashDetector& d, CrashInput& in, int ticks, uint64_t* at_us = nullptr) {
  for (int i = 0; i < ticks; ++i) {
    in.now_us += kTickUs;
    const Crash c = d.update(in);
    if (c != Crash::kNone) {
      if (at_us) *at_us = in.now_us;
      return c;
    }
  }
  return Crash::kNone;
}

TEST(CrashDetect, FlipTripsAfterItsHoldTimeOnceAndNamesIt) {
  CrashDetector d;
  CrashInput in = hovering();
  EXPECT_EQ(run(d, in, 500), Crash::kNone);
  in.tilt_deg = 150.0f;
  const uint64_t start = in.now_us;
  uint64_t at = 0;
  EXPECT_EQ(run(d, in, 500, &at), Crash::kFlip);
  EXPECT_GE(at - start, CrashDetector::kFlipHoldUs);
  EXPECT_LE(at - start, CrashDetector::kFlipHoldUs + kTickUs);
  EXPECT_EQ(run(d, in, 100), Crash::kNone);   // reported once
  EXPECT_EQ(d.last(), Crash::kFlip);
  EXPECT_STREQ(canopy::stages::to_string(Crash::kFlip), "flip");
  in.armed = false;                            // disarmed and armed again: watches again
  run(d, in, 1);
  in.armed = true;
  EXPECT_EQ(run(d, in, 500), Crash::kFlip);
}

TEST(CrashDetect, SteepButBriefOrBelowTheBoundIsNotAFlip) {
  CrashDetector d;
  CrashInput in = hovering();
  in.tilt_deg = 70.0f;   // an aggressive bank
  EXPECT_EQ(run(d, in, 2000), Crash::kNone);
  for (int k = 0; k < 20; ++k) {   // brief excursions past the bound (a flip manoeuvre's pass)
    in.tilt_deg = 120.0f;
    EXPECT_EQ(run(d, in, static_cast<int>(CrashDetector::kFlipHoldUs / kTickUs) - 5), Crash::kNone);
    in.tilt_deg = 10.0f;
    EXPECT_EQ(run(d, in, 50), Crash::kNone);
  }
}

TEST(CrashDetect, FreeFallOnlyWhileThrustIsAskedFor) {
  CrashDetector d;
  CrashInput in = hovering();
  in.accel_m_s2 = V(0, 0, -0.3f);
  in.collective = 0.1f;   // the pilot cut the throttle: falling is what was asked
  EXPECT_EQ(run(d, in, 1000), Crash::kNone);
  in.collective = 0.7f;   // thrust asked, none felt
  const uint64_t start = in.now_us;
  uint64_t at = 0;
  EXPECT_EQ(run(d, in, 1000, &at), Crash::kFreeFall);
  EXPECT_LE(at - start, CrashDetector::kFreeFallHoldUs + kTickUs);
  CrashDetector ground;
  CrashInput on_ground = hovering();
  on_ground.in_air = false;
  on_ground.accel_m_s2 = V(0, 0, -0.3f);
  EXPECT_EQ(run(ground, on_ground, 1000), Crash::kNone);
}

TEST(CrashDetect, ImpactIsASpikeAfterSpeedThenStillness) {
  CrashDetector d;
  CrashInput in = hovering();
  in.speed_m_s = 7.0f;
  EXPECT_EQ(run(d, in, 50), Crash::kNone);
  in.accel_m_s2 = V(0, 0, -80.0f);   // the hit
  EXPECT_EQ(run(d, in, 1), Crash::kNone);
  in.accel_m_s2 = V(0, 0, -kG);      // lying still
  in.speed_m_s = 0.0f;
  in.gyro_rad_s = V::Zero();
  uint64_t at = 0;
  const uint64_t hit = in.now_us;
  EXPECT_EQ(run(d, in, 500, &at), Crash::kImpact);
  EXPECT_LE(at - hit, CrashDetector::kStillHoldUs + kTickUs);
}

TEST(CrashDetect, ALandingSpikeOrASpikeThatFliesOnIsNoImpact) {
  CrashDetector d;
  CrashInput in = hovering();
  in.speed_m_s = 0.5f;                // touchdown at the landing speed
  run(d, in, 50);
  in.accel_m_s2 = V(0, 0, -60.0f);
  EXPECT_EQ(run(d, in, 2), Crash::kNone);
  in.accel_m_s2 = V(0, 0, -kG);
  in.speed_m_s = 0.0f;
  EXPECT_EQ(run(d, in, 1000), Crash::kNone);
  // Fast, a bump, and it flies on (rotating, accelerating): no impact, then still much later.
  CrashDetector e;
  CrashInput f = hovering();
  f.speed_m_s = 5.0f;
  run(e, f, 10);
  f.accel_m_s2 = V(0, 0, -50.0f);
  run(e, f, 1);
  f.accel_m_s2 = V(3, 0, -14.0f);
  f.gyro_rad_s = V(2, 0, 0);
  EXPECT_EQ(run(e, f, static_cast<int>(CrashDetector::kImpactSettleUs / kTickUs) + 10), Crash::kNone);
  f.accel_m_s2 = V(0, 0, -kG);
  f.gyro_rad_s = V::Zero();
  f.speed_m_s = 0.0f;
  EXPECT_EQ(run(e, f, 500), Crash::kNone);
}

TEST(CrashDetect, NonFiniteInputIsIgnoredAndDisarmedNeverTrips) {
  CrashDetector d;
  CrashInput in = hovering();
  in.tilt_deg = NAN;
  EXPECT_EQ(run(d, in, 500), Crash::kNone);
  in.tilt_deg = 180.0f;
  in.armed = false;
  EXPECT_EQ(run(d, in, 500), Crash::kNone);
}

}  // namespace
