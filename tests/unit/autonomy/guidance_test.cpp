// Guidance: network outputs -> validated setpoint (hold on bad or stale input, limits reported).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "firmware/autonomy/autonomy.hpp"

namespace canopy::autonomy {
namespace {

constexpr float kPi = 3.14159265f;
// A height inside the default band (the vehicle at kH above ground, NED z = -kH).
constexpr float kH = 0.5f * (kDefaultHeightMinM + kDefaultHeightMaxM);
// One label period after the capture: a quaternion's turn has ramped to exactly its label.
constexpr uint64_t kOneStepUs = static_cast<uint64_t>(kDefaultStepPeriodS * 1e6f + 0.5f);

VehicleState at(float n, float e, float d, float height, float yaw = 0.0f) {
  VehicleState s;
  s.position_ned_m = Vec3<float>(n, e, d);
  s.height_agl_m = height;
  s.yaw_rad = yaw;
  s.valid = true;
  return s;
}

// Offset (x, y, z) and a level quaternion with heading yaw.
NetworkValues out(float x, float y, float z, float yaw = 0.0f) {
  return {x, y, z, std::cos(yaw / 2), 0.0f, 0.0f, std::sin(yaw / 2)};
}

// The firmware's defaults for the forest model: heading-frame waypoints, nose along the step.
Guidance heading_bearing() {
  Guidance g;
  GuidanceConfig c;
  c.frame = WaypointFrame::kHeading;
  c.yaw_source = YawSource::kBearing;
  EXPECT_TRUE(g.configure(c));
  return g;
}

TEST(Guidance, HoldsBeforeAnyOutput) {
  Guidance g;
  const Setpoint sp = g.update(1000, at(1, 2, -kH, kH));
  EXPECT_TRUE(sp.hold);
  EXPECT_EQ(sp.reason, Reason::kNoOutput);
  EXPECT_FLOAT_EQ(sp.velocity_ned_m_s.norm(), 0.0f);
  EXPECT_FLOAT_EQ(sp.position_ned_m.x(), 1.0f);
  EXPECT_FLOAT_EQ(sp.position_ned_m.y(), 2.0f);
}

TEST(Guidance, FollowsValidWaypointDirection) {
  Guidance g;
  const VehicleState s = at(0, 0, -kH, kH);
  // 3 cm north-east per 50 ms step: 0.6 m/s north, 0.2 m/s east (below the limit).
  ASSERT_EQ(g.submit(out(0.03f, 0.01f, 0.0f), 1000, s), Reason::kNone);
  const Setpoint sp = g.update(2000, s);
  EXPECT_FALSE(sp.hold);
  EXPECT_EQ(sp.reason, Reason::kNone);
  EXPECT_NEAR(sp.velocity_ned_m_s.x(), 0.6f, 1e-4f);
  EXPECT_NEAR(sp.velocity_ned_m_s.y(), 0.2f, 1e-4f);
  EXPECT_FALSE(sp.speed_limited);
  EXPECT_EQ(g.counters().accepted.value, 1u);
}

TEST(Guidance, RejectsNaNWaypointAndHolds) {
  Guidance g;
  const VehicleState s = at(5, -1, -kH, kH, 0.3f);
  ASSERT_EQ(g.submit(out(0.05f, 0, 0), 1000, s), Reason::kNone);
  EXPECT_FALSE(g.update(1500, s).hold);
  NetworkValues bad = out(0.05f, 0, 0);
  bad[1] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(g.submit(bad, 2000, s), Reason::kNotFinite);
  const Setpoint sp = g.update(2500, s);
  EXPECT_TRUE(sp.hold);
  EXPECT_EQ(sp.reason, Reason::kNotFinite);
  EXPECT_FLOAT_EQ(sp.velocity_ned_m_s.norm(), 0.0f);
  EXPECT_FLOAT_EQ(sp.position_ned_m.x(), 5.0f);
  EXPECT_FLOAT_EQ(sp.yaw_rad, 0.3f);
  EXPECT_EQ(g.counters().count(Reason::kNotFinite), 1u);
}

TEST(Guidance, RejectsInfiniteQuaternion) {
  Guidance g;
  NetworkValues bad = out(0.05f, 0, 0);
  bad[6] = std::numeric_limits<float>::infinity();
  EXPECT_EQ(g.submit(bad, 1000, at(0, 0, -kH, kH)), Reason::kNotFinite);
  EXPECT_TRUE(g.update(1100, at(0, 0, -kH, kH)).hold);
}

TEST(Guidance, RejectsWaypointBeyondLimit) {
  Guidance g;
  const float lim = g.config().waypoint_max_m;
  EXPECT_EQ(g.submit(out(lim * 0.9f, 0, 0), 1000, at(0, 0, -kH, kH)), Reason::kNone);
  EXPECT_EQ(g.submit(out(lim * 0.8f, lim * 0.8f, 0), 2000, at(0, 0, -kH, kH)),
            Reason::kWaypointRange);
  const Setpoint sp = g.update(2100, at(0, 0, -kH, kH));
  EXPECT_TRUE(sp.hold);
  EXPECT_EQ(sp.reason, Reason::kWaypointRange);
  EXPECT_EQ(g.counters().count(Reason::kWaypointRange), 1u);
}

TEST(Guidance, RejectsQuaternionNormFarFromOne) {
  Guidance g;
  NetworkValues v = out(0.05f, 0, 0);
  for (int i = 3; i < 7; ++i) v[static_cast<std::size_t>(i)] *= 1.5f;
  EXPECT_EQ(g.submit(v, 1000, at(0, 0, -kH, kH)), Reason::kQuatNorm);
  NetworkValues zero = out(0.05f, 0, 0);
  zero[3] = zero[4] = zero[5] = zero[6] = 0.0f;
  EXPECT_EQ(g.submit(zero, 1100, at(0, 0, -kH, kH)), Reason::kQuatNorm);
  // Slightly off unit (int8 outputs are never exactly 1) is accepted.
  NetworkValues near = out(0.05f, 0, 0);
  for (int i = 3; i < 7; ++i) near[static_cast<std::size_t>(i)] *= 1.05f;
  EXPECT_EQ(g.submit(near, 1200, at(0, 0, -kH, kH)), Reason::kNone);
  EXPECT_EQ(g.counters().count(Reason::kQuatNorm), 2u);
}

TEST(Guidance, StaleOutputHolds) {
  Guidance g;
  const VehicleState s = at(0, 0, -kH, kH);
  ASSERT_EQ(g.submit(out(0.05f, 0, 0), 1000, s), Reason::kNone);
  const uint64_t age = g.config().max_age_us;
  EXPECT_FALSE(g.update(1000 + age, s).hold);
  for (int i = 1; i <= 5; ++i) {
    const Setpoint sp = g.update(1000 + age + static_cast<uint64_t>(i), s);
    EXPECT_TRUE(sp.hold);
    EXPECT_EQ(sp.reason, Reason::kStale);
  }
  EXPECT_EQ(g.counters().count(Reason::kStale), 1u);   // once per output, not per update
  // A fresh output resumes.
  ASSERT_EQ(g.submit(out(0.05f, 0, 0), 1000 + age + 10, s), Reason::kNone);
  EXPECT_FALSE(g.update(1000 + age + 20, s).hold);
}

TEST(Guidance, FutureTimestampHolds) {
  Guidance g;
  const VehicleState s = at(0, 0, -kH, kH);
  ASSERT_EQ(g.submit(out(0.05f, 0, 0), 50'000, s), Reason::kNone);
  const Setpoint sp = g.update(10'000, s);
  EXPECT_TRUE(sp.hold);
  EXPECT_EQ(sp.reason, Reason::kFromFuture);
}

TEST(Guidance, InvalidEstimateHolds) {
  Guidance g;
  VehicleState s = at(0, 0, -kH, kH);
  ASSERT_EQ(g.submit(out(0.05f, 0, 0), 1000, s), Reason::kNone);
  s.valid = false;
  const Setpoint sp = g.update(1100, s);
  EXPECT_TRUE(sp.hold);
  EXPECT_EQ(sp.reason, Reason::kNoEstimate);
}

TEST(Guidance, HoldKeepsThePositionWhereHoldingBegan) {
  Guidance g;
  const Setpoint a = g.update(1000, at(1, 1, -kH, kH));
  const Setpoint b = g.update(2000, at(1.3f, 0.8f, -kH, kH));   // drifted while holding
  EXPECT_TRUE(b.hold);
  EXPECT_FLOAT_EQ(b.position_ned_m.x(), a.position_ned_m.x());
  EXPECT_FLOAT_EQ(b.position_ned_m.y(), a.position_ned_m.y());
}

TEST(Guidance, SpeedLimitedToParam) {
  Guidance g;
  const VehicleState s = at(0, 0, -kH, kH);
  // 0.5 m per step = 10 m/s requested.
  ASSERT_EQ(g.submit(out(0.3f, 0.4f, 0.0f), 1000, s), Reason::kNone);
  Setpoint sp = g.update(1100, s);
  EXPECT_TRUE(sp.speed_limited);
  EXPECT_NEAR(sp.velocity_ned_m_s.norm(), kDefaultSpeedMaxMS, 1e-5f);
  EXPECT_NEAR(sp.velocity_ned_m_s.y() / sp.velocity_ned_m_s.x(), 0.4f / 0.3f, 1e-4f);

  GuidanceConfig c = g.config();
  c.speed_max_m_s = 0.4f;
  ASSERT_TRUE(g.configure(c));
  sp = g.update(1200, s);
  EXPECT_NEAR(sp.velocity_ned_m_s.norm(), 0.4f, 1e-5f);
}

TEST(Guidance, AltitudeBandReportedAtCeiling) {
  Guidance g;
  const float top = g.config().height_max_m;
  const VehicleState s = at(0, 0, -(top - 0.02f), top - 0.02f);
  // Climb 5 cm (NED z up = negative): would leave the band.
  ASSERT_EQ(g.submit(out(0.03f, 0, -0.05f), 1000, s), Reason::kNone);
  const Setpoint sp = g.update(1100, s);
  EXPECT_FALSE(sp.hold);
  EXPECT_EQ(sp.band, BandLimit::kCeiling);
  EXPECT_FLOAT_EQ(sp.height_sp_m, top);
  EXPECT_NEAR(sp.position_ned_m.z(), -top, 1e-5f);
  EXPECT_EQ(g.counters().band_limited.value, 1u);
}

TEST(Guidance, AltitudeBandReportedAtFloor) {
  Guidance g;
  const float bottom = g.config().height_min_m;
  const VehicleState s = at(0, 0, -(bottom + 0.01f), bottom + 0.01f);
  ASSERT_EQ(g.submit(out(0.03f, 0, 0.05f), 1000, s), Reason::kNone);   // descend 5 cm
  const Setpoint sp = g.update(1100, s);
  EXPECT_EQ(sp.band, BandLimit::kFloor);
  EXPECT_FLOAT_EQ(sp.height_sp_m, bottom);
  EXPECT_LE(sp.velocity_ned_m_s.z(), 0.0f);   // no feed-forward further down
}

TEST(Guidance, InsideBandNotReported) {
  Guidance g;
  const VehicleState s = at(0, 0, -kH, kH);
  ASSERT_EQ(g.submit(out(0.03f, 0, -0.02f), 1000, s), Reason::kNone);
  const Setpoint sp = g.update(1100, s);
  EXPECT_EQ(sp.band, BandLimit::kNone);
  EXPECT_NEAR(sp.height_sp_m, kH + 0.02f, 1e-5f);
  EXPECT_EQ(g.counters().band_limited.value, 0u);
}

TEST(Guidance, YawFromQuaternionOrBearing) {
  Guidance g;
  // 0.03 rad in one 50 ms label: 34 deg/s, under the turn-rate limit.
  const VehicleState s = at(0, 0, -kH, kH);
  ASSERT_EQ(g.submit(out(0.0f, 0.05f, 0.0f, 0.03f), 1000, s), Reason::kNone);
  EXPECT_NEAR(g.update(1000 + kOneStepUs, s).yaw_rad, 0.03f, 1e-5f);
  // The negated quaternion is the same attitude.
  NetworkValues neg = out(0.0f, 0.05f, 0.0f, 0.03f);
  for (int i = 3; i < 7; ++i) neg[static_cast<std::size_t>(i)] = -neg[static_cast<std::size_t>(i)];
  ASSERT_EQ(g.submit(neg, 1200, s), Reason::kNone);
  EXPECT_NEAR(g.update(1200 + kOneStepUs, s).yaw_rad, 0.03f, 1e-5f);

  GuidanceConfig c = g.config();
  c.yaw_source = YawSource::kBearing;
  ASSERT_TRUE(g.configure(c));
  ASSERT_EQ(g.submit(out(0.0f, 0.05f, 0.0f, 0.7f), 1400, s), Reason::kNone);
  EXPECT_NEAR(g.update(1500, s).yaw_rad, kPi / 2, 1e-5f);   // due east
}

TEST(Guidance, BearingWithoutAStepTurnsByTheQuaternion) {
  // The expert stops in front of a trunk and turns on the spot: the step is too short to have a
  // bearing, so the yaw comes from the quaternion (the turn) instead of being held.
  Guidance g = heading_bearing();
  const VehicleState s = at(0, 0, -kH, kH, 0.5f);
  ASSERT_EQ(g.submit(out(0.002f, 0.0f, 0.0f, 0.03f), 1000, s), Reason::kNone);   // 2 mm, turn 0.03 rad
  EXPECT_NEAR(g.update(1000 + kOneStepUs, s).yaw_rad, 0.53f, 1e-5f);
  // A step long enough keeps the bearing, whatever the quaternion says.
  ASSERT_EQ(g.submit(out(0.0f, 0.04f, 0.0f, 0.03f), 1200, s), Reason::kNone);    // 4 cm to the right
  EXPECT_NEAR(g.update(1300, s).yaw_rad, 0.5f + kPi / 2, 1e-5f);
}

TEST(Guidance, AQuaternionTurnIsARateFollowedWhileTheOutputIsFresh) {
  // The expert turns on the spot at 35 deg/s: 1.75 deg per 50 ms label. The target ramps from
  // the yaw at capture at that rate, with the rate as a feed-forward, so a vehicle whose network
  // runs slower than the labels (10 Hz against 20) still turns at the expert's rate.
  Guidance g = heading_bearing();
  const float turn = 1.75f * kPi / 180.0f;
  const float rate = turn / kDefaultStepPeriodS;
  const VehicleState s = at(0, 0, -kH, kH, 0.5f);
  ASSERT_EQ(g.submit(out(0.0f, 0.0f, 0.0f, turn), 1000, s), Reason::kNone);   // stopped, turning
  Setpoint sp = g.update(1000, s);
  EXPECT_NEAR(sp.yaw_rad, 0.5f, 1e-5f);                  // at capture: the capture yaw
  EXPECT_NEAR(sp.yaw_rate_rad_s, rate, 1e-4f);           // 35 deg/s
  sp = g.update(1000 + 2 * kOneStepUs, s);
  EXPECT_NEAR(sp.yaw_rad, 0.5f + 2.0f * turn, 1e-5f);   // two labels' turn 100 ms later
  // Stale: hold, no turn.
  GuidanceConfig c = g.config();
  sp = g.update(1000 + c.max_age_us + 1, s);
  EXPECT_TRUE(sp.hold);
  EXPECT_FLOAT_EQ(sp.yaw_rate_rad_s, 0.0f);
  // A step long enough for a bearing is a direction, not a turn: no rate.
  ASSERT_EQ(g.submit(out(0.04f, 0.0f, 0.0f, turn), 2000, s), Reason::kNone);
  sp = g.update(2000 + 2 * kOneStepUs, s);
  EXPECT_NEAR(sp.yaw_rad, 0.5f, 1e-5f);
  EXPECT_FLOAT_EQ(sp.yaw_rate_rad_s, 0.0f);
  // Half the label period (the firmware's auto_pace 2): twice the rate, 70 deg/s, with the
  // turn-rate limit raised to let it through (as auto_speed is raised with the pace).
  c.step_period_s = 0.5f * kDefaultStepPeriodS;
  c.yaw_rate_max_rad_s = kMaxYawRateLimitRadS;
  ASSERT_TRUE(g.configure(c));
  ASSERT_EQ(g.submit(out(0.0f, 0.0f, 0.0f, turn), 3000, s), Reason::kNone);
  EXPECT_NEAR(g.update(3000, s).yaw_rate_rad_s, 2.0f * rate, 1e-4f);
}

TEST(Guidance, ATurnFasterThanTheRateLimitIsCutAndSaid) {
  // 5 deg in one 50 ms label is 100 deg/s: above the 45 deg/s default the turn is flown at the
  // limit, the ramp follows the limited rate, and the setpoint says so; either way round.
  Guidance g = heading_bearing();
  const float limit = g.config().yaw_rate_max_rad_s;
  EXPECT_NEAR(limit, 45.0f * kPi / 180.0f, 1e-6f);
  const VehicleState s = at(0, 0, -kH, kH, 0.5f);
  for (const float sign : {1.0f, -1.0f}) {
    ASSERT_EQ(g.submit(out(0.0f, 0.0f, 0.0f, sign * 5.0f * kPi / 180.0f), 1000, s), Reason::kNone);
    const Setpoint sp = g.update(1000 + 2 * kOneStepUs, s);
    EXPECT_NEAR(sp.yaw_rate_rad_s, sign * limit, 1e-5f);
    EXPECT_TRUE(sp.yaw_rate_limited);
    EXPECT_NEAR(sp.yaw_rad, 0.5f + sign * limit * 2.0f * kDefaultStepPeriodS, 1e-5f);
  }
  // Under the limit: the network's own rate, not flagged.
  ASSERT_EQ(g.submit(out(0.0f, 0.0f, 0.0f, 1.75f * kPi / 180.0f), 2000, s), Reason::kNone);
  const Setpoint under = g.update(2000, s);
  EXPECT_NEAR(under.yaw_rate_rad_s, 35.0f * kPi / 180.0f, 1e-4f);
  EXPECT_FALSE(under.yaw_rate_limited);
  // A raised limit lets the same 100 deg/s through.
  GuidanceConfig c = g.config();
  c.yaw_rate_max_rad_s = 2.0f * kPi;
  ASSERT_TRUE(g.configure(c));
  ASSERT_EQ(g.submit(out(0.0f, 0.0f, 0.0f, 5.0f * kPi / 180.0f), 3000, s), Reason::kNone);
  EXPECT_NEAR(g.update(3000, s).yaw_rate_rad_s, 100.0f * kPi / 180.0f, 1e-3f);
}

TEST(Guidance, HeadingFrameRotatesOffsetByYawAtCapture) {
  Guidance g;
  GuidanceConfig c;
  c.frame = WaypointFrame::kHeading;
  ASSERT_TRUE(g.configure(c));
  const VehicleState s = at(0, 0, -kH, kH, kPi / 2);   // facing east
  ASSERT_EQ(g.submit(out(0.04f, 0.0f, 0.0f, kPi / 2), 1000, s), Reason::kNone);   // forward
  const Setpoint sp = g.update(1100, s);
  EXPECT_NEAR(sp.velocity_ned_m_s.x(), 0.0f, 1e-5f);
  EXPECT_NEAR(sp.velocity_ned_m_s.y(), 0.8f, 1e-5f);
}

TEST(Guidance, BadConfigRefusedByName) {
  Guidance g;
  GuidanceConfig c;
  c.speed_max_m_s = 0.0f;
  auto r = g.configure(c);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), ConfigError::kSpeedLimit);
  for (const float bad : {0.0f, -1.0f, 7.0f, std::nanf("")}) {   // 7 rad/s: over 360 deg/s
    c = GuidanceConfig{};
    c.yaw_rate_max_rad_s = bad;
    r = g.configure(c);
    ASSERT_FALSE(r) << bad;
    EXPECT_EQ(r.error(), std::isnan(bad) ? ConfigError::kNonFinite : ConfigError::kYawRateLimit) << bad;
  }
  c = GuidanceConfig{};
  c.height_max_m = c.height_min_m;
  r = g.configure(c);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), ConfigError::kHeightBand);
  c = GuidanceConfig{};
  c.waypoint_max_m = std::numeric_limits<float>::quiet_NaN();
  r = g.configure(c);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), ConfigError::kNonFinite);
  EXPECT_FLOAT_EQ(g.config().speed_max_m_s, kDefaultSpeedMaxMS);   // unchanged
}

TEST(Guidance, FenceRadiusOutOfRangeRefusedByName) {
  Guidance g;
  GuidanceConfig c;
  c.fence_radius_m = -1.0f;
  auto r = g.configure(c);
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error(), ConfigError::kFenceRadius);
  c.fence_radius_m = kMaxFenceRadiusM * 2.0f;
  EXPECT_FALSE(g.configure(c));
  c.fence_radius_m = 0.0f;
  EXPECT_TRUE(g.configure(c));
}

Guidance fenced(float radius, float home_n = 0.0f, float home_e = 0.0f) {
  Guidance g;
  GuidanceConfig c;
  c.fence_radius_m = radius;
  EXPECT_TRUE(g.configure(c));
  g.set_home(home_n, home_e);
  return g;
}

TEST(Guidance, FenceOffLetsTheStepOut) {
  Guidance g = fenced(0.0f);
  const VehicleState s = at(500, 0, -kH, kH);   // far from home
  ASSERT_EQ(g.submit(out(0.05f, 0, 0), 1000, s), Reason::kNone);
  const Setpoint sp = g.update(2000, s);
  EXPECT_EQ(sp.fence, FenceAction::kNone);
  EXPECT_NEAR(sp.velocity_ned_m_s.x(), 1.0f, 1e-4f);
  EXPECT_NEAR(sp.home_distance_m, 500.0f, 1e-3f);
}

TEST(Guidance, InsideTheBandTheFenceDoesNothing) {
  Guidance g = fenced(40.0f, 10.0f, 0.0f);
  const VehicleState s = at(10 + 40 - kFenceBandM - 0.5f, 0, -kH, kH);   // just short of the band
  ASSERT_EQ(g.submit(out(0.05f, 0, 0), 1000, s), Reason::kNone);
  const Setpoint sp = g.update(2000, s);
  EXPECT_EQ(sp.fence, FenceAction::kNone);
  EXPECT_NEAR(sp.velocity_ned_m_s.x(), 1.0f, 1e-4f);
  EXPECT_EQ(g.counters().fence_turns.value, 0u);
}

TEST(Guidance, AStepOutOfTheFenceStopsAndTurnsTowardsHome) {
  Guidance g = fenced(40.0f, 10.0f, -5.0f);
  // 37 m east of home (in the band), facing east, the network stepping east.
  VehicleState s = at(10, 32, -kH, kH, kPi / 2);
  ASSERT_EQ(g.submit(out(0, 0.05f, 0, 0.0f), 1000, s), Reason::kNone);   // world frame
  Setpoint sp = g.update(2000, s);
  EXPECT_FALSE(sp.hold);
  EXPECT_EQ(sp.fence, FenceAction::kTurning);
  EXPECT_NEAR(sp.velocity_ned_m_s.head<2>().norm(), 0.0f, 1e-6f);   // stopped
  EXPECT_NEAR(sp.yaw_rad, -kPi / 2, 1e-4f);                          // home is west
  EXPECT_EQ(g.counters().fence_turns.value, 1u);
  // Half-way round (facing north, 90 deg off): still stopped, one turn counted.
  s.yaw_rad = 0.0f;
  sp = g.update(3000, s);
  EXPECT_EQ(sp.fence, FenceAction::kTurning);
  EXPECT_EQ(g.counters().fence_turns.value, 1u);
  // Facing within 30 deg of home: the turn is over, the network's step is followed again.
  s.yaw_rad = -kPi / 2 + 20.0f * kPi / 180.0f;
  ASSERT_EQ(g.submit(out(0, -0.05f, 0, 0.0f), 4000, s), Reason::kNone);   // now stepping west
  sp = g.update(4000 + kOneStepUs, s);
  EXPECT_EQ(sp.fence, FenceAction::kNone);
  EXPECT_NEAR(sp.velocity_ned_m_s.y(), -1.0f, 1e-4f);
  // The network's yaw (north) again, turned towards at the turn-rate limit.
  EXPECT_NEAR(sp.yaw_rad, s.yaw_rad + g.config().yaw_rate_max_rad_s * kDefaultStepPeriodS, 1e-4f);
  EXPECT_TRUE(sp.yaw_rate_limited);
}

TEST(Guidance, FacingHomeAnOutwardStepLosesOnlyItsOutwardPart) {
  Guidance g = fenced(40.0f);
  // 38 m north, facing home (south), the network stepping north-east: the east part stays.
  const VehicleState s = at(38, 0, -kH, kH, kPi);
  ASSERT_EQ(g.submit(out(0.02f, 0.03f, 0), 1000, s), Reason::kNone);
  const Setpoint sp = g.update(2000, s);
  EXPECT_EQ(sp.fence, FenceAction::kLimited);
  EXPECT_NEAR(sp.velocity_ned_m_s.x(), 0.0f, 1e-5f);
  EXPECT_GT(sp.velocity_ned_m_s.y(), 0.5f);
  EXPECT_EQ(g.counters().fence_turns.value, 0u);   // already facing in: no turn
}

TEST(Guidance, OutsideTheFenceTheTurnFliesBackIn) {
  Guidance g = fenced(40.0f);
  const VehicleState s = at(0, -43, -kH, kH, -kPi / 2);   // 3 m beyond, facing out (west)
  ASSERT_EQ(g.submit(out(0, -0.05f, 0), 1000, s), Reason::kNone);
  const Setpoint sp = g.update(2000, s);
  EXPECT_EQ(sp.fence, FenceAction::kTurning);
  EXPECT_NEAR(sp.velocity_ned_m_s.y(), kDefaultSpeedMaxMS, 1e-4f);   // east, towards home
  EXPECT_NEAR(sp.velocity_ned_m_s.x(), 0.0f, 1e-5f);
  EXPECT_NEAR(sp.yaw_rad, kPi / 2, 1e-4f);
}

TEST(Guidance, ASmallFenceActsOnItsOuterHalf) {
  Guidance g = fenced(4.0f);   // the band is 2 m, not 5 m (home stays outside it)
  ASSERT_EQ(g.submit(out(0.05f, 0, 0), 1000, at(1.5f, 0, -kH, kH)), Reason::kNone);
  EXPECT_EQ(g.update(2000, at(1.5f, 0, -kH, kH)).fence, FenceAction::kNone);
  EXPECT_EQ(g.update(2000, at(2.5f, 0, -kH, kH)).fence, FenceAction::kTurning);   // facing out
}

TEST(Guidance, TurningOnTheSpotInTheBandStartsNoFenceTurn) {
  Guidance g;
  GuidanceConfig c;
  c.fence_radius_m = 40.0f;
  c.yaw_source = YawSource::kBearing;   // the firmware's default
  ASSERT_TRUE(g.configure(c));
  // 37 m north, 60 deg off home (south), the network stopped (a 2 mm step pointing out) and
  // turning on the spot by its quaternion: its yaw is followed, no turn back is started.
  const float yaw = kPi - 60.0f * kPi / 180.0f;
  const VehicleState s = at(37, 0, -kH, kH, yaw);
  ASSERT_EQ(g.submit(out(0.002f, 0.0f, 0, yaw + 0.03f), 1000, s), Reason::kNone);
  const Setpoint sp = g.update(1000 + kOneStepUs, s);
  EXPECT_EQ(sp.fence, FenceAction::kLimited);
  EXPECT_NEAR(sp.velocity_ned_m_s.x(), 0.0f, 1e-6f);        // its outward part is still cut
  EXPECT_NEAR(math::wrap_pi(sp.yaw_rad - (yaw + 0.03f)), 0.0f, 1e-4f);   // the network's turn
  EXPECT_EQ(g.counters().fence_turns.value, 0u);
  // The same step outside the circle does turn it back.
  const VehicleState beyond = at(41, 0, -kH, kH, yaw);
  ASSERT_EQ(g.submit(out(0.002f, 0.0f, 0, yaw + 0.2f), 3000, beyond), Reason::kNone);
  EXPECT_EQ(g.update(4000, beyond).fence, FenceAction::kTurning);
  EXPECT_EQ(g.counters().fence_turns.value, 1u);
}

TEST(Guidance, AStepMoreAlongTheFenceThanOutSlidesAlongIt) {
  Guidance g = fenced(40.0f);
  // 37 m north (in the band), facing east, 90 deg off home; the network steps east and a little
  // north (20 deg off the fence's tangent, 70 deg off straight out): no turn back, the north part
  // is cut, and the vehicle slides east along the fence.
  const VehicleState s = at(37, 0, -kH, kH, kPi / 2);
  const float off = 20.0f * kPi / 180.0f;
  ASSERT_EQ(g.submit(out(0.05f * std::sin(off), 0.05f * std::cos(off), 0), 1000, s), Reason::kNone);
  const Setpoint sp = g.update(2000, s);
  EXPECT_EQ(sp.fence, FenceAction::kLimited);
  EXPECT_NEAR(sp.velocity_ned_m_s.x(), 0.0f, 1e-5f);
  EXPECT_NEAR(sp.velocity_ned_m_s.y(), std::cos(off), 1e-4f);
  EXPECT_NEAR(sp.yaw_rad, kPi / 2, 1e-4f);   // the nose along the slide (east), not the step
  EXPECT_EQ(g.counters().fence_turns.value, 0u);
  // 30 deg off straight out (inside the 45 deg cone): that one turns back.
  const float steep = 60.0f * kPi / 180.0f;   // 60 deg off the tangent
  ASSERT_EQ(g.submit(out(0.05f * std::sin(steep), 0.05f * std::cos(steep), 0), 3000, s), Reason::kNone);
  EXPECT_EQ(g.update(4000, s).fence, FenceAction::kTurning);
  EXPECT_EQ(g.counters().fence_turns.value, 1u);
}

TEST(Guidance, AnInwardStepInTheBandIsNotTouched) {
  Guidance g = fenced(40.0f);
  const VehicleState s = at(37, 0, -kH, kH, 0.0f);   // in the band, facing out
  ASSERT_EQ(g.submit(out(-0.03f, 0.02f, 0), 1000, s), Reason::kNone);   // stepping in
  const Setpoint sp = g.update(2000, s);
  EXPECT_EQ(sp.fence, FenceAction::kNone);
  EXPECT_NEAR(sp.velocity_ned_m_s.x(), -0.6f, 1e-4f);
  EXPECT_NEAR(sp.velocity_ned_m_s.y(), 0.4f, 1e-4f);
}

}  // namespace
}  // namespace canopy::autonomy
